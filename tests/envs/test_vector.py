import numpy as np
import pytest

import tacbench


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_env_each_copy_own_seed(mode):
    venv = tacbench.make_vec("stack_cube", 2, vectorization=mode, observe_rgb=False)
    try:
        obs, _ = venv.reset(seed=7)
        assert obs["proprio"].shape == (2, 22)
        obs, r, term, trunc, info = venv.step(np.zeros((2, 7), dtype=np.float32))
        assert r.shape == (2,)
    finally:
        venv.close()
    single = tacbench.make("stack_cube", observe_rgb=False)
    # copy 1 was seeded with 7 + 1: same cube positions as a single env seeded with 8
    single.reset(seed=8)
    np.testing.assert_allclose(obs["proprio"][1], single.step(np.zeros(7))[0]["proprio"], atol=1e-6)


def test_make_vec_bad_input():
    with pytest.raises(ValueError):
        tacbench.make_vec("stack_cube", 0)
    with pytest.raises(ValueError, match="vectorization"):
        tacbench.make_vec("stack_cube", 1, vectorization="threads")
