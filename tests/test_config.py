from pathlib import Path

import pydantic
import pytest

from darcjax import config as cfglib
from darcjax.config import ConfigError

CONFIGS = sorted(Path(__file__).parent.parent.joinpath("configs").glob("*.yaml"))


def test_shipped_configs_all_load():
    names = {p.stem for p in CONFIGS}
    for required in (
        "quick",
        "corridor_3m",
        "corridor_2m",
        "general",
        "general_cpu",
        "ddpg",
        "td3",
        "da_ddpg",
        "darc",
        "peemef_darc",
        "paper_literal",
    ):
        assert required in names
    for p in CONFIGS:
        cfglib.load(p)


def test_quick_is_the_packaged_default():
    c = cfglib.load(cfglib.builtin_config_path("quick"))
    assert c.env.arena == "open"


def test_unknown_key_is_an_error_naming_it(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("env:\n  arena: open\n  num_env: 3\n")
    with pytest.raises(ConfigError, match=r"env\.num_env: unknown key"):
        cfglib.load(f)
    f.write_text("enviroment:\n  arena: open\n")
    with pytest.raises(ConfigError, match="enviroment: unknown key"):
        cfglib.load(f)


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("env.num_envs=0", r"env\.num_envs: Input should be greater than 0 \(got 0\)"),
        (
            "env.arena=moon",
            r"env\.arena: Input should be 'open', .*'random', 'mix', 'heldout' or 'validation' \(got 'moon'\)",
        ),
        (
            "agent.algo=sac",
            r"agent\.algo: Input should be 'darc', 'td3', 'ddpg', 'da_ddpg' or 'ppo' \(got 'sac'\)",
        ),
        ("pools.mix_ratio=1.5", r"pools\.mix_ratio: Input should be less than or equal to 1 \(got 1.5\)"),
        ("agent.gamma=1.0", r"agent\.gamma: Input should be less than 1"),
        ("agent.batch_size=big", r"agent\.batch_size: Input should be a valid integer"),
        ("env.lidar_min_range=4.0", r"lidar_min_range \(4.0\) must be below env.lidar_max_range \(3.5\)"),
        ("agent.critic_hidden=[64]", r"needs at least two layers"),
        ("planner.resolution=0", r"planner\.resolution: Input should be greater than 0 \(got 0\)"),
        ("planner.turn_margin=1.2", r"planner\.turn_margin: Input should be less than or equal to 1"),
        (
            "planner.min_lookahead=2.0",
            r"planner\.min_lookahead \(2.0\) must not exceed planner\.lookahead \(0.8\)",
        ),
        ("planner.recovery_steps=-1", r"planner\.recovery_steps: Input should be greater than or equal to 0"),
        (
            "pools.excellent_capacity=100",
            r"^invalid config \S+quick.yaml: pools\.excellent_capacity \(100\) is below the excellent rows of one "
            r"batch \(agent\.batch_size 256 x pools\.mix_ratio 0\.7 = 179\)",
        ),
        ("env.num_envs={a: 1}", r"env\.num_envs: Input should be a valid integer \(got \{'a': 1\}\)"),
        ("env.base_dynamics=rk4", r"env\.base_dynamics: Input should be 'mjx' or 'unicycle' \(got 'rk4'\)"),
        (
            "agent.exploration_noise_max=0.05",
            r"agent\.exploration_noise_max 0\.05 is below agent\.exploration_noise 0\.1; it must be at least",
        ),
    ],
)
def test_bad_values_name_field_value_and_allowed(override, pattern):
    with pytest.raises(ConfigError, match=pattern):
        cfglib.load(cfglib.builtin_config_path("quick"), [override])


@pytest.mark.parametrize("contacts", ["env.contacts=true", "env.collision_rule=beams"])
def test_unicycle_base_refuses_contacts(contacts):
    """The written-out base update has no contacts: set or implied (the beams rule), they are an error."""
    quick = cfglib.builtin_config_path("quick")
    with pytest.raises(ConfigError, match="base_dynamics 'unicycle' has no contacts"):
        cfglib.load(quick, ["env.base_dynamics=unicycle", contacts])
    assert cfglib.load(quick, ["env.base_dynamics=mjx", contacts]).env.base_dynamics == "mjx"


def test_override_syntax_errors():
    with pytest.raises(ConfigError, match="section.field=value"):
        cfglib.load(cfglib.builtin_config_path("quick"), ["num_envs=3"])
    with pytest.raises(ConfigError, match="section.field=value"):
        cfglib.load(cfglib.builtin_config_path("quick"), ["env.num_envs"])


def test_overrides_parse_yaml_values():
    c = cfglib.load(
        cfglib.builtin_config_path("quick"),
        ["env.num_envs=8", "agent.actor_hidden=[16, 16]", "env.max_angular_velocity=null"],
    )
    assert c.env.num_envs == 8
    assert c.agent.actor_hidden == (16, 16)
    assert c.env.max_angular_velocity is None


def test_base_merges_field_by_field(tmp_path):
    (tmp_path / "a.yaml").write_text("env:\n  arena: corridor_2m\n  num_envs: 7\nagent:\n  tau: 0.01\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nenv:\n  num_envs: 9\n")
    c = cfglib.load(tmp_path / "b.yaml")
    assert (c.env.arena, c.env.num_envs, c.agent.tau) == ("corridor_2m", 9, 0.01)
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(ConfigError, match="includes itself"):
        cfglib.load(tmp_path / "loop.yaml")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        cfglib.load(tmp_path / "nope.yaml")
    (tmp_path / "bad.yaml").write_text("env: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        cfglib.load(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        cfglib.load(tmp_path / "list.yaml")


def test_frozen_and_round_trip(tmp_path):
    c = cfglib.load(cfglib.builtin_config_path("quick"), ["agent.actor_hidden=[8, 4]"])
    with pytest.raises(pydantic.ValidationError):
        c.env.num_envs = 3
    cfglib.dump(c, tmp_path / "out.yaml")
    assert cfglib.load(tmp_path / "out.yaml") == c
    assert hash(c) == hash(cfglib.load(tmp_path / "out.yaml"))


def test_replace_validates():
    c = cfglib.Config()
    assert c.replace(env={"num_envs": 4}).env.num_envs == 4
    with pytest.raises(ConfigError, match="num_envs"):
        c.replace(env={"num_envs": -4})
    with pytest.raises(ConfigError, match="unknown config section"):
        c.replace(nope={"a": 1})


@pytest.mark.parametrize(
    "name", ["quick", "corridor_3m", "corridor_2m", "general", "darc_pee", "peemef_darc"]
)
def test_shipped_configs_keep_the_whole_run_in_the_ordinary_pool(name):
    # Overwriting the first 1M of corridor_3m's 2.03M transitions undid the learned policy (docs/results.md).
    from darcjax.trainer import stored_transitions

    cfg = cfglib.load(CONFIGS[0].parent / f"{name}.yaml")
    demos = 2000 if cfg.pools.demonstrations and cfg.pools.demonstrations_into == "ordinary" else 0
    assert stored_transitions(cfg) + demos <= cfg.pools.ordinary_capacity
    literal = cfglib.load(CONFIGS[0].parent / "paper_literal.yaml")
    assert literal.pools.ordinary_capacity == 1_000_000 < stored_transitions(literal)


@pytest.mark.parametrize(
    "field",
    [
        "agent.action_penalty=0.5",
        "agent.exploration_noise_max=0.3",
        "agent.lr_decay_updates=10",
        "agent.lr_decay_updates=run",
    ],
)
def test_ppo_refuses_the_off_policy_learner_fields(field):
    ppo = cfglib.builtin_config_path("ppo")
    with pytest.raises(ConfigError, match=rf"agent\.algo ppo does not read {field.split('=')[0]}"):
        cfglib.load(ppo, [field])
    cfglib.load(ppo)  # as shipped it sets none of them
    cfglib.load(cfglib.builtin_config_path("quick"), [field])  # the off-policy agents read them


def test_a_decay_over_the_run_counts_the_runs_updates():
    quick = cfglib.builtin_config_path("quick")
    over = [
        "train.total_env_steps=90",
        "env.num_envs=4",
        "train.chunk_iterations=5",
        "train.updates_per_iteration=3",
    ]
    cfg = cfglib.load(quick, [*over, "agent.lr_decay_updates=run"])
    # 90 steps in chunks of 5 iterations x 4 envs = 20 steps: 5 whole chunks, 5 x 5 x 3 = 75 updates.
    assert cfg.agent.lr_decay_updates == "run" and cfg.agent_updates() == 75
    assert cfg.agent_config().lr_decay_updates == 75
    assert cfg.agent_config() == cfg.agent.model_copy(update={"lr_decay_updates": 75})
    # The run's length decides it, also through replace; the config keeps the word, not the count.
    longer = cfg.replace(train={"total_env_steps": 200})
    assert longer.agent_config().lr_decay_updates == 10 * 5 * 3
    assert cfglib.from_dict(cfg.to_dict(), source="round trip") == cfg
    assert cfg.to_dict()["agent"]["lr_decay_updates"] == "run"
    # the shipped configs' decays, at their lengths
    assert (
        cfglib.load(cfglib.builtin_config_path("corridor_3m_fast")).agent_config().lr_decay_updates == 23_600
    )
    assert cfglib.load(cfglib.builtin_config_path("general")).agent_config().lr_decay_updates == 117_200
    plain = cfglib.load(quick, over)
    assert plain.agent_config() is plain.agent  # nothing to resolve
    assert (
        cfglib.load(quick, [*over, "agent.lr_decay_updates=run", "agent.algo=ddpg"])
        .agent_config()
        .lr_decay_updates
        == 75
    )


@pytest.mark.parametrize("algo", ["td3", "da_ddpg"])
def test_a_decay_over_the_run_is_refused_where_networks_step_at_other_rates(algo):
    with pytest.raises(ConfigError, match=rf"lr_decay_updates 'run' counts the run's updates, but {algo}"):
        cfglib.load(cfglib.builtin_config_path("quick"), [f"agent.algo={algo}", "agent.lr_decay_updates=run"])


def test_an_agent_config_with_run_left_unresolved_is_refused_by_the_optimisers():
    from darcjax.algo.common import optimisers

    with pytest.raises(ValueError, match="Config.agent_config"):
        optimisers(cfglib.AgentConfig(lr_decay_updates="run"))
