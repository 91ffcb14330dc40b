"""``agents.expert`` (the planner guidance of ``agents.ppo``), ``agents.ppo_run`` (checkpoints,
resume) and ``agents.ppo_curve`` (time to quality): naive twins and exact equalities."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

import agents  # noqa: E402
from agents import expert as E  # noqa: E402
from agents import ppo as P  # noqa: E402
from agents import ppo_curve as C  # noqa: E402
from agents import ppo_policy, ppo_run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_old_import_paths_give_the_moved_objects():
    assert P.expert_target is E.expert_target is ppo_policy.expert_target
    assert P.ExpertBuffer is E.ExpertBuffer is ppo_policy.ExpertBuffer
    assert P.subset_view is E.subset_view
    for name in ("check_args", "parse_lattice", "parse_seeds", "parse_env_kwargs",
                 "policy_kwargs", "command_line", "TRAIN_SEED_STOP"):  # fmt: skip
        assert getattr(P, name) is getattr(ppo_run, name)
    assert P.ENV_ID_V1 == "ShearBand-v1"


def test_inactive_guide_adds_nothing_and_draws_no_random_numbers():
    args = SimpleNamespace(expert_coef=0.0, expert_labels=64, expert_temperature=0.0,
                           expert_buffer=100, expert_batch=8)  # fmt: skip
    g = E.ExpertGuide(args, t_roll=3, n=4, n_state=26, field_shape=None, k=21)
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    g.start_rollout()
    g.label(0, None, torch.zeros((4, 21)), rng)
    g.end_rollout(torch.zeros((12, 26)), None)
    assert g.cross_entropy(None, torch.arange(6), torch.zeros((6, 21)), rng) is None
    assert g.buffer is None and g.mean_regret() is None and g.seconds == 0.0
    assert rng.bit_generator.state == before


class _FakeEnv:
    """Planner returns q[i, k] = i + k / 10 (its choice: the largest k)."""

    def expert(self, idx):
        return np.asarray(idx, float)[:, None] + np.arange(5)[None, :] / 10


def test_guide_labels_the_planners_choice_and_its_cross_entropy_matches_a_naive_twin():
    ns = SimpleNamespace(expert_coef=1.0, expert_labels=4, expert_temperature=0.0,
                         expert_buffer=0, expert_batch=4)  # fmt: skip
    g = E.ExpertGuide(ns, t_roll=2, n=3, n_state=7, field_shape=None, k=5)
    assert g.n_lab == 2  # ceil(4 labels / 2 steps), at most the 3 lattices
    rng = np.random.default_rng(1)
    g.start_rollout()
    logits = torch.zeros((3, 5))
    logits[:, 1] = 1.0  # the policy's argmax: k = 1, the planner's: k = 4
    for t in range(2):
        g.label(t, _FakeEnv(), logits, rng)
    assert int(g.lab.sum()) == 4 and g.lab.sum(dim=1).tolist() == [2, 2]
    np.testing.assert_allclose(g.mean_regret(), 0.3, rtol=1e-12)  # q[., 4] - q[., 1]
    b_s = torch.zeros((6, 7))
    g.end_rollout(b_s, None)
    assert torch.equal(g.b_tgt[g.b_lab].argmax(dim=1), torch.full((4,), 4))
    mb = torch.tensor([0, 1, 2, 3, 4, 5])
    mb_logits = torch.randn((6, 5), generator=torch.Generator().manual_seed(0))
    ce = g.cross_entropy(None, mb, mb_logits, rng)
    lab = g.b_lab.numpy()
    logq = torch.log_softmax(mb_logits, dim=1).numpy()
    np.testing.assert_allclose(float(ce), -logq[lab, 4].mean(), rtol=1e-6)


def test_buffer_keeps_the_last_states_in_order():
    buf = E.ExpertBuffer(3, n_state=2, field_shape=None, k=2)
    s = torch.arange(10, dtype=torch.float32).reshape(5, 2)
    buf.push(s, None, torch.ones((5, 2)))
    assert buf.size == 3 and buf.ptr == 2
    assert sorted(buf.s[:, 0].tolist()) == [4.0, 6.0, 8.0]  # rows 2, 3, 4


TINY = dict(lattice="8x8", env_kwargs=["budget=8"], num_envs=4, total_timesteps=64,
            num_minibatches=2, update_epochs=1, eval_seeds="10000:10002", eval_every=1,
            progress_bar=False)  # fmt: skip


def _params(run: Path, name: str) -> dict[str, torch.Tensor]:
    return agents.load_policy(run / f"{name}.safetensors").module.state_dict()


@pytest.mark.slow  # two tiny trainings and a resume: ~15 s on a loaded machine
def test_a_resumed_run_ends_with_the_parameters_of_the_uninterrupted_one(tmp_path, monkeypatch):
    # two updates; the checkpoint after the first is kept and the run resumed from it
    saved = {}
    write = ppo_run.write_checkpoint

    def keep_first(run_dir, state):
        write(run_dir, state)
        if state["update"] == 1:
            saved["blob"] = (Path(run_dir) / ppo_run.CHECKPOINT).read_bytes()

    monkeypatch.setattr(P, "write_checkpoint", keep_first)
    full = P.train(P.Args(**TINY, run_root=str(tmp_path / "a")))
    monkeypatch.setattr(P, "write_checkpoint", write)
    again = tmp_path / "b" / full.name
    shutil.copytree(full, again)
    (again / ppo_run.CHECKPOINT).write_bytes(saved["blob"])
    assert P.resume(again) == again
    for name in ("model", "model_final"):
        a, b = _params(full, name), _params(again, name)
        assert all(torch.equal(a[k], b[k]) for k in a)
    assert (full / "curve.csv").read_text().count("\n") == 4  # header, start, 2 updates
    assert (again / "curve.csv").read_text().count("\n") == 4


def test_resume_refuses_a_directory_without_a_checkpoint(tmp_path, capsys):
    with pytest.raises(ValueError, match="checkpoint.pkl"):
        P.resume(tmp_path)
    for argv in (["--resume", str(tmp_path)], ["--resume"]):
        with pytest.raises(SystemExit) as e:
            P.main(argv)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "checkpoint.pkl" in err and "--resume takes one run directory" in err


def _row(update, frac, steps, sec):
    return {"update": update, "env_steps": steps, "train_s": sec, "wall_s": sec + 1,
            "gap_fraction": frac, "normalised_return": 0.8 + frac / 10, "mean_return": 3.0,
            "vs_greedy": frac / 10}  # fmt: skip


def test_time_to_quality_is_the_first_evaluation_that_reaches_the_fraction():
    curve = [_row(0, 0.5, 0, 0.0), _row(1, -0.2, 10, 60.0), _row(2, 0.01, 20, 120.0),
             _row(3, -0.1, 30, 180.0), _row(4, 0.3, 40, 240.0)]  # fmt: skip
    hit = C.time_to_quality(curve, 0.0)  # the start (update 0) never counts
    assert hit["update"] == 2 and hit["env_steps"] == 20 and hit["train_min"] == 2.0
    assert hit["wall_min"] == round(121 / 60, 2)
    assert C.time_to_quality(curve, 0.25)["update"] == 4
    assert C.time_to_quality(curve, 0.5) is None
    meta = {"command": "c", "train": {"learning_curve": curve, "eval_seeds": [0, 2],
            "eval_greedy_normalised_return": 0.8, "env_steps": 40, "train_s": 240.0,
            "wall_s": 241.0}}  # fmt: skip
    s = C.summary(meta)
    assert s["time_to_quality"]["greedy"]["update"] == 2
    assert s["best"]["update"] == 4 and s["last"]["update"] == 4
    miss = C.summary(meta | {"train": meta["train"] | {"learning_curve": curve[:4]}})
    assert miss["time_to_quality"]["greedy_plus_quarter_gap"] == {
        "reached": False,
        "within_wall_min": round(181 / 60, 2),
        "best_gap_fraction": 0.01,
    }
