"""The smallest training setting of the test suite: ``configs/quick.yaml`` with these overrides trains 80
env steps of 4 open-room envs and 16-unit networks in seconds (a few chunks, evaluations and checkpoints)."""

TINY = [
    "env.arena=open",
    "env.num_envs=4",
    "env.max_steps=40",
    "agent.actor_hidden=[16, 16]",
    "agent.critic_hidden=[16, 16]",
    "agent.batch_size=16",
    "pools.ordinary_capacity=2000",
    "pools.excellent_capacity=500",
    "pools.repartition_every=4",
    "train.warmup_transitions=64",
    "train.updates_per_iteration=1",
    "train.chunk_iterations=5",
    "train.total_env_steps=80",
    "train.eval_every=40",
    "train.eval_envs=4",
    "train.eval_episodes=4",
    "train.checkpoint_every=20",
    "train.keep_checkpoints=10",
]
