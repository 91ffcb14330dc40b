# PPO hyperparameters for agents/train.py, the RL Zoo's layout: env id -> `default` (an
# anchor) -> one entry per lattice size `{Ly}x{Lx}` that merges it (`<<: *anchor`; a nested
# mapping it changes merges that mapping's own anchor). A size without an entry trains on
# `default`. Floats in exponent notation need `!!float` (YAML 1.1). Override any entry on the
# command line: `--hp n_steps=128 policy_kwargs.net_arch.pi=[32]`.
ShearBand-v0:
  default: &v0
    n_timesteps: 2000000        # env steps over all lattices
    n_envs: 16                  # lattices stepped together by the native batched env
    max_episode_steps: 256      # the registered time limit
    env_kwargs: {}              # ShearBand-v0 keywords (task, stress_limit, ...); ly, lx from the size
    policy: MlpPolicy           # ActorCriticPolicy; the features come from the extractor below
    n_steps: 256                # steps per lattice per rollout: one episode
    batch_size: 1024
    n_epochs: 4
    learning_rate: !!float 3e-4
    gamma: 0.995                # horizon ~200 steps: the objective is the 256-step return
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs: &v0_policy
      features_extractor: lattice_cnn   # agents.features.LatticeCNN
      features_extractor_kwargs: &v0_features
        features_dim: 128
        channels: [8, 16]
        strides: [1, 1]
        summary: true                   # append stress, bulk density and look-aheads
      net_arch: {pi: [64], vf: [64]}
      activation_fn: tanh
      log_std_init: -1.0                # start with a std of 0.37 in action units, not 1
  16x16:
    <<: *v0
  32x32:
    <<: *v0
    policy_kwargs:
      <<: *v0_policy
      features_extractor_kwargs:
        <<: *v0_features
        strides: [2, 1]                 # halve the map first: the cost of a 16 x 16 lattice
ShearBand-v1:
  default: &v1
    n_timesteps: 2000000        # env steps over all lattices
    n_envs: 64                  # lattices stepped together by the native batched env
    # no max_episode_steps: the budget (ceil(3 Ly / 4) steps) terminates every episode
    env_kwargs: {lookahead: true}   # ShearBand-v1 keywords; ly, lx from the size
    policy: MultiInputPolicy    # MultiInputActorCriticPolicy on the Dict observation
    n_steps: 12                 # steps per lattice per rollout: one 16 x 16 episode (its budget)
    batch_size: 256             # 64 x 12 = 768 steps a rollout: 3 minibatches
    n_epochs: 4
    learning_rate: !!float 3e-4
    gamma: 0.99                 # 12- or 24-step episodes: nearly undiscounted
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:              # SB3's CombinedExtractor: field and state flattened, joined
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
      log_std_init: -1.0        # start with a std of 0.37 in action units, not 1
  16x16:
    <<: *v1
  32x32:
    <<: *v1
    n_steps: 24                 # the 32 x 32 budget, ceil(3 * 32 / 4)
    batch_size: 512
