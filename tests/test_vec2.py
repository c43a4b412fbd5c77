"""jaxdraw.engine.vec2: the written-out planar dot product is the reduction's value, bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdraw.engine import vec2


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dot_and_norm2_equal_the_reduction_bit_for_bit(dtype):
    rng = np.random.default_rng(7)
    # Magnitudes over many decades and both signs, so that rounding of the sum shows if the order differed.
    a = jnp.asarray(rng.standard_normal((4096, 3, 2)) * 10.0 ** rng.integers(-8, 8, (4096, 3, 1)), dtype)
    b = jnp.asarray(rng.standard_normal((4096, 3, 2)) * 10.0 ** rng.integers(-8, 8, (4096, 3, 1)), dtype)
    reduced = jax.jit(lambda a, b: jnp.sum(a * b, axis=-1))(a, b)
    written = jax.jit(vec2.dot)(a, b)
    assert written.dtype == dtype and written.shape == (4096, 3)
    assert np.array_equal(np.asarray(written), np.asarray(reduced))
    assert np.array_equal(np.asarray(jax.jit(vec2.norm2)(a)), np.asarray(jax.jit(lambda a: jnp.sum(a * a, -1))(a)))
    # and it is the dot product: against float64 numpy within float rounding
    exact = np.einsum("...k,...k->...", np.asarray(a, np.float64), np.asarray(b, np.float64))
    scale = np.einsum("...k,...k->...", np.abs(np.asarray(a, np.float64)), np.abs(np.asarray(b, np.float64)))
    assert np.all(np.abs(np.asarray(written, np.float64) - exact) <= 4 * np.finfo(dtype).eps * scale)


def test_it_takes_numpy_arrays_too():
    assert vec2.norm2(np.array([[3.0, 4.0]])).tolist() == [25.0]
    assert vec2.dot(np.array([1.0, 2.0]), np.array([3.0, -1.0])) == 1.0
