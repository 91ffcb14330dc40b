"""A feature extractor for the small lattices of ``ShearBand-v0``.

SB3's ``NatureCNN`` wants uint8 images of at least 36 x 36 (its 8 x 8 stride-4 first layer);
the observation here is a float32 ``(C, Ly, Lx)`` field in [0, 1] on 16 x 16 or 32 x 32. The
extractor keeps the lattice's geometry: its 3 x 3 convolutions pad *circularly* along ``y``
when the rows are periodic (a band that leaves the top re-enters at the bottom) and with zeros
along ``x`` (the band's ends are free; ``x`` does not wrap). Stride-1 convolutions keep every
site (a stride of 2 can halve larger maps), and global mean and max pooling make the features
independent of the lattice size, so one architecture serves 16 x 16 and 32 x 32.

Optionally (``summary=True``, the default) a few exact scalars are computed from the
observation and appended: the band's mean density ``sigma`` (the stress), the mean density off
the band (``avrho``), and two one-step look-aheads, the mean density of the weakest path after
the band's elements are set to 1 (what a ``[1, 1]`` refresh would make the stress) and to the
stress limit's usual value 0.5. They are a minimal-path dynamic programme over the observed
field, the same stencil as the model's, with no learnable weights; a CNN with a receptive field
of a few sites cannot compute a minimum over whole paths.
"""

from __future__ import annotations

import gymnasium as gym
import torch
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from core.stencils import predecessor_offsets

LATTICES = ("site", "tilted")
BOUNDARIES = ("periodic", "open")
# The refresh values of the look-ahead features (``[v, v]`` refreshes of the current band).
LOOKAHEAD_VALUES = (1.0, 0.5)


class LatticeConv(nn.Module):
    """A 3 x 3 convolution that pads circularly along ``y`` (periodic rows) and with zeros
    along ``x``; with stride 1 the output keeps the input's ``(Ly, Lx)``, with stride 2 it
    halves it (rounding up)."""

    def __init__(self, c_in: int, c_out: int, periodic_y: bool, stride: int = 1) -> None:
        super().__init__()
        self.periodic_y = periodic_y
        self.conv = nn.Conv2d(c_in, c_out, kernel_size=3, stride=stride, padding=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.periodic_y:
            x = F.pad(x, (0, 0, 1, 1), mode="circular")  # rows (dim -2) wrap
            x = F.pad(x, (1, 1, 0, 0))  # columns (dim -1): zeros
        else:
            x = F.pad(x, (1, 1, 1, 1))
        return self.conv(x)


def min_path_density(
    rho: torch.Tensor, lattice: str = "site", boundary: str = "periodic"
) -> torch.Tensor:
    """The mean density of the minimal band of each field in ``rho`` (``(B, Ly, Lx)``), ``(B,)``.

    The model's dynamic programme, column by column, generated from the stencil table of
    ``core``'s band search (``core.stencils.PRED_OFFSETS``): a band has one element per column
    ``x``; ``(x, y)`` is reached from ``(x - 1, y + d)`` with ``d`` in ``{-1, 0, 1}`` on the
    ``site`` lattice, and in ``{-1, 0}`` if ``x + y`` is even, else ``{0, 1}``, on the
    ``tilted`` one; ``periodic`` rows wrap (``y = -1`` is ``Ly - 1``), ``open`` walls forbid
    leaving ``0 <= y < Ly``. The band's density is the mean of its ``Lx`` elements, and the
    minimal band has the least.
    """
    if lattice not in LATTICES or boundary not in BOUNDARIES:
        raise ValueError(
            f"lattice must be one of {LATTICES} and boundary one of {BOUNDARIES}, "
            f"got {lattice!r}, {boundary!r}"
        )
    _, ly, lx = rho.shape
    inf = torch.full_like(rho[:, :1, 0], float("inf"))

    periodic = boundary == "periodic"

    def from_below(c):  # c[y-1] at row y
        return torch.roll(c, 1, dims=1) if periodic else torch.cat([inf, c[:, :-1]], 1)

    def from_above(c):  # c[y+1] at row y
        return torch.roll(c, -1, dims=1) if periodic else torch.cat([c[:, 1:], inf], 1)

    shifts = {-1: from_below, 0: lambda c: c, 1: from_above}
    offsets = [predecessor_offsets(lattice, p) for p in (0, 1)]  # core.stencils' table
    rows = torch.arange(ly, device=rho.device)
    cost = rho[:, :, 0]
    for x in range(1, lx):
        # (x, y) is reached from (x - 1, y + d), d in the offsets of the parity of x + y
        shifted = {d: shifts[d](cost) for d in sorted(set(offsets[0]) | set(offsets[1]))}
        best_by_parity = []
        for offs in offsets:
            b = shifted[offs[0]]
            for d in offs[1:]:
                b = torch.minimum(b, shifted[d])
            best_by_parity.append(b)
        if offsets[0] == offsets[1]:
            best = best_by_parity[0]
        else:
            odd = ((x + rows) % 2 == 1)[None, :]
            best = torch.where(odd, best_by_parity[1], best_by_parity[0])
        cost = rho[:, :, x] + best
    return cost.min(dim=1).values / lx


class LatticeCNN(BaseFeaturesExtractor):
    """Small CNN for ``(C, Ly, Lx)`` lattices; see the module docstring.

    Args:
        observation_space: the env's ``Box(0, 1, (C, Ly, Lx), float32)``.
        features_dim: the size of the output features.
        channels: the output channels of the successive 3 x 3 convolutions.
        strides: their strides (default all 1); a stride of 2 halves the map, which keeps
            the cost of 32 x 32 lattices near that of 16 x 16 ones.
        lattice: the env's lattice (``site`` or ``tilted``), for the look-ahead features.
        boundary: ``periodic`` (circular padding along ``y``) or ``open`` (zero padding).
        summary: append the exact scalars (stress, bulk density, look-aheads); they need the
            band channel (``band_channel=True``); without it only the mean density is added.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        features_dim: int = 128,
        channels: tuple[int, ...] | list[int] = (8, 16),
        strides: tuple[int, ...] | list[int] | None = None,
        lattice: str = "site",
        boundary: str = "periodic",
        summary: bool = True,
    ) -> None:
        super().__init__(observation_space, features_dim)
        shape = observation_space.shape
        if len(shape) != 3:
            raise ValueError(f"LatticeCNN needs (C, Ly, Lx) observations, got shape {shape}")
        if lattice not in LATTICES or boundary not in BOUNDARIES:
            raise ValueError(
                f"lattice must be one of {LATTICES} and boundary one of {BOUNDARIES}, "
                f"got {lattice!r}, {boundary!r}"
            )
        self.lattice, self.boundary, self.summary = lattice, boundary, bool(summary)
        self.has_band = shape[0] >= 2
        strides = (1,) * len(channels) if strides is None else tuple(strides)
        if len(strides) != len(channels) or not all(s in (1, 2) for s in strides):
            raise ValueError(f"strides must be 1 or 2, one per channel entry; got {strides}")
        layers: list[nn.Module] = []
        c = shape[0]
        for c_out, stride in zip(channels, strides, strict=True):
            layers += [LatticeConv(c, c_out, boundary == "periodic", stride), nn.ReLU()]
            c = c_out
        self.cnn = nn.Sequential(*layers)
        self.n_summary = (2 + len(LOOKAHEAD_VALUES) if self.has_band else 1) if summary else 0
        self.linear = nn.Sequential(nn.Linear(2 * c + self.n_summary, features_dim), nn.ReLU())

    @torch.no_grad()
    def summary_features(self, obs: torch.Tensor) -> torch.Tensor:
        """The exact scalars, ``(B, n_summary)``: ``[sigma, avrho, lookahead(1), lookahead(.5)]``
        with the band channel, ``[mean density]`` without."""
        rho = obs[:, 0]
        if not self.has_band:
            return rho.mean(dim=(1, 2))[:, None]
        band = obs[:, 1] > 0.5
        on = band.sum(dim=(1, 2)).clamp(min=1)
        s_band = (rho * band).sum(dim=(1, 2))
        sigma = s_band / on
        avrho = (rho.sum(dim=(1, 2)) - s_band) / (rho[0].numel() - on).clamp(min=1)
        feats = [sigma, avrho]
        for v in LOOKAHEAD_VALUES:
            after = torch.where(band, torch.full_like(rho, v), rho)
            feats.append(min_path_density(after, self.lattice, self.boundary))
        return torch.stack(feats, dim=1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.cnn(obs)
        parts = [h.mean(dim=(2, 3)), h.amax(dim=(2, 3))]
        if self.summary:
            parts.append(self.summary_features(obs))
        return self.linear(torch.cat(parts, dim=1))
