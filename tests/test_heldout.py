"""The held-out benchmark cannot be trained on: its generator seeds differ from every training seed by a
purpose word, its layouts are none of the training layouts, and configs refuse held-out sets as a training
arena, a mix family or demonstration arenas."""

import numpy as np
import pytest

from darcjax import config as cfglib
from darcjax.config import EVALUATION_ONLY, MIX_FAMILIES, ConfigError
from darcjax.env import families, layouts
from darcjax.env.families import FAMILIES, HELDOUT, HELDOUT_ENTROPY, TRAIN, VALIDATION, VALIDATION_ENTROPY

ENV = cfglib.EnvConfig()


def _signature(lay):
    """A layout's geometry, exactly: bounds, start and every obstacle's shape and pose."""
    obs = tuple(sorted((o.shape, o.x, o.y, o.yaw) for o in lay.obstacles))
    return (lay.bounds, lay.start, obs)


def _raw(purpose, entropy, name, n):
    fam = FAMILIES[name]
    return [_signature(fam.draw(families.rng_for(purpose, entropy, fam, i), ENV)) for i in range(n)]


def test_heldout_and_training_seeds_differ_by_their_purpose_word_whatever_the_training_seed():
    # The seed of layout i of family f is SeedSequence(entropy, spawn_key=(purpose, f, i)): training seeds
    # carry TRAIN, held-out ones HELDOUT, so even a training run with layout_seed = HELDOUT_ENTROPY gets
    # other generator states than the held-out set, index for index.
    assert TRAIN != HELDOUT
    for name in ("corridor", "rooms"):
        fam = FAMILIES[name]
        held = {
            tuple(np.random.SeedSequence(HELDOUT_ENTROPY, spawn_key=(HELDOUT, fam.key, i)).generate_state(4))
            for i in range(1000)
        }
        assert len(held) == 1000
        for entropy in (0, 1, 7, HELDOUT_ENTROPY):
            train = {
                tuple(np.random.SeedSequence(entropy, spawn_key=(TRAIN, fam.key, i)).generate_state(4))
                for i in range(1000)
            }
            assert not held & train, (name, entropy)
        # rng_for is exactly that seed
        a = families.rng_for(HELDOUT, HELDOUT_ENTROPY, fam, 3).uniform(size=4)
        b = np.random.default_rng(
            np.random.SeedSequence(HELDOUT_ENTROPY, spawn_key=(HELDOUT, fam.key, 3))
        ).uniform(size=4)
        np.testing.assert_array_equal(a, b)
    # the family words are distinct, and every bank a training config can build is drawn with TRAIN
    assert len({f.key for f in FAMILIES.values()}) == len(FAMILIES)
    for seed in (0, HELDOUT_ENTROPY):
        purpose, entropy, plan = families.bank_plan(
            cfglib.EnvConfig(arena="mix", layout_seed=seed, mix_layouts=8)
        )
        assert purpose == TRAIN and entropy == seed and len(plan) == 8
    purpose, entropy, _ = families.bank_plan(cfglib.EnvConfig(arena="heldout"))
    assert (purpose, entropy) == (HELDOUT, HELDOUT_ENTROPY)
    purpose, entropy, plan = families.bank_plan(cfglib.EnvConfig(arena="validation", validation_layouts=6))
    assert (purpose, entropy) == (VALIDATION, VALIDATION_ENTROPY) and len(plan) == 6


def test_validation_seeds_differ_from_heldout_and_training_seeds():
    # The validation set chooses checkpoints; the benchmark must not be what chose them, nor training what
    # is validated on. Three purpose words, index for index and family for family, whatever the entropies.
    assert len({TRAIN, HELDOUT, VALIDATION}) == 3
    for name in ("corridor", "rooms"):
        key = FAMILIES[name].key

        def states(purpose, entropy, key=key):
            return {
                tuple(np.random.SeedSequence(entropy, spawn_key=(purpose, key, i)).generate_state(4))
                for i in range(1000)
            }

        val = states(VALIDATION, VALIDATION_ENTROPY)
        assert len(val) == 1000
        assert not val & states(HELDOUT, HELDOUT_ENTROPY)
        for entropy in (0, 1, VALIDATION_ENTROPY, HELDOUT_ENTROPY):
            assert not val & states(TRAIN, entropy), (name, entropy)


def test_no_heldout_layout_is_a_training_layout():
    # The procedural held-out set's first 1000 layouts of each family (the raw draws the bank starts from)
    # against the training banks of several seeds, and the named held-out sets against all of them.
    held = {s for name in ("corridor", "rooms") for s in _raw(HELDOUT, HELDOUT_ENTROPY, name, 500)}
    assert len(held) == 1000
    val = {s for name in ("corridor", "rooms") for s in _raw(VALIDATION, VALIDATION_ENTROPY, name, 500)}
    assert len(val) == 1000 and not val & held
    named = {_signature(layouts.arena(n)) for n in ("corridor_3m_test", "corridor_2m_test", "maze")}
    for seed in (0, 1, HELDOUT_ENTROPY):
        for name in MIX_FAMILIES:
            train = set(_raw(TRAIN, seed, name, 300))
            assert not held & train, (seed, name)
            assert not val & train, (seed, name)
            assert not named & train, (seed, name)


@pytest.mark.parametrize("arena", EVALUATION_ONLY)
def test_a_heldout_set_is_refused_as_the_training_arena(arena):
    with pytest.raises(ConfigError, match=f"env.arena '{arena}' is a held-out set or the validation set"):
        cfglib.load(cfglib.builtin_config_path("quick"), [f"env.arena={arena}"])
    # ... but is an evaluation arena
    cfg = cfglib.load(cfglib.builtin_config_path("quick"), [f"train.eval_arena={arena}"])
    assert cfg.train.eval_arena == arena


@pytest.mark.parametrize("family", EVALUATION_ONLY)
def test_a_heldout_set_is_refused_as_a_mix_family(family):
    with pytest.raises(ConfigError, match=f"{family} is held out"):
        cfglib.load(cfglib.builtin_config_path("general"), [f"env.mix={{corridor: 1, {family}: 1}}"])


def test_mix_weights_are_validated():
    quick = cfglib.builtin_config_path("quick")
    with pytest.raises(ConfigError, match="unknown family 'hall'"):
        cfglib.load(quick, ["env.mix={hall: 1}"])
    with pytest.raises(ConfigError, match="at least one family with a positive weight"):
        cfglib.load(quick, ["env.mix={corridor: 0}"])
    with pytest.raises(ConfigError, match="env.mix"):
        cfglib.load(quick, ["env.mix={corridor: -1}"])
    c = cfglib.load(quick, ["env.arena=mix", "env.mix={rooms: 2, corridor: 1}"])
    assert c.env.mix_weights() == {"corridor": 1.0, "rooms": 2.0}
    assert cfglib.from_dict(c.to_dict()) == c  # a mapping in YAML, the same config back


def test_demonstrations_are_not_recorded_in_heldout_sets(tmp_path, capsys):
    from darcjax import collect
    from darcjax.demonstrations import collect as record

    for arena in EVALUATION_ONLY:
        # the library refuses it too, before building anything
        with pytest.raises(ValueError, match=f"{arena} is evaluation only"):
            record(cfglib.load(cfglib.builtin_config_path("quick")), 10, arenas=["open", arena])
        with pytest.raises(SystemExit) as e:
            collect.parse_args(
                [
                    "--config",
                    str(cfglib.builtin_config_path("quick")),
                    "--transitions",
                    "10",
                    "--out",
                    str(tmp_path / "d.npz"),
                    "--arenas",
                    f"open,{arena}",
                ]
            )
        assert e.value.code == 2 and f"{arena} is a held-out set (evaluation only)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("arena", "purpose", "entropy", "n"),
    [("heldout", HELDOUT, HELDOUT_ENTROPY, 6), ("validation", VALIDATION, VALIDATION_ENTROPY, 4)],
)
def test_the_reserved_banks_are_their_reserved_layouts_in_order(arena, purpose, entropy, n):
    from darcjax.env import make

    env = make(arena, **{f"{arena}_layouts": n}, goal_candidates=4)
    plan = families.assign(dict(families.HELDOUT_MIX), n)
    for v, (name, i) in zip(env.variants, plan, strict=True):
        fam = FAMILIES[name]
        first = fam.draw(families.rng_for(purpose, entropy, fam, i), env.config)
        assert (
            v.obstacles == first.obstacles and v.bounds == first.bounds
        )  # (each drew a usable layout first)
    assert [v.name for v in env.variants] == ["corridor", "rooms"] * (n // 2)
