"""Multi-agent safe RL on PettingZoo parallel envs (docs/multi_agent.md): the sampler over N copies of a
ParallelEnv, per-agent networks, the sequence factor M of HAPPO-style updates, per-agent critics and the
training loop. The algorithms themselves are in cmdp/algorithms/ (ippo, mappo, happo, hatrpo, mappo_lag,
macpo), registered with the single-agent ones."""
