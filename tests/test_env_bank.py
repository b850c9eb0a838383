"""The start bank: the default-config episodes are bit-identical to those of the code before the layout
mix (a reference file), built or loaded from the cache; cache keys; procedural bank shapes and resets."""

import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import make_default_episodes as ref  # noqa: E402


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA / "default_episodes.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("cache", [False, True], ids=["built", "cached"])
@pytest.mark.parametrize("name", list(ref.CASES))
def test_default_episodes_are_bit_identical_to_the_reference(
    name, cache, reference, tmp_path_factory, monkeypatch
):
    monkeypatch.setenv("DARCJAX_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "bank-cache"))
    arena, overrides = ref.CASES[name]
    got = ref.rollout(arena, {**overrides, "bank_cache": cache})
    for k, v in got.items():
        np.testing.assert_array_equal(v, reference[f"{name}/{k}"], err_msg=f"{name}: {k}")
