"""Planar vectors: the dot product of [..., 2] arrays, written out.

``dot(a, b) = a_x b_x + a_y b_y`` over a last axis of length 2, as two
products and one sum rather than ``jnp.sum(a * b, axis=-1)``. XLA's CPU
backend hands a reduction over a last axis to a library kernel of its own (a
``ynn_fusion`` in the compiled program) that does not fuse with the loop
around it and, for an axis of two, costs far more than the arithmetic
(measured figures in ``benchmarks/README.md``). The written-out form fuses.
Its value is the reduction's as such (a reduction of two numbers adds them
to its zero first, which changes neither; ``tests/test_vec2.py``), but
inside a larger fusion the compiler may round it otherwise (most likely by
joining one product and the sum into a fused multiply-add; not checked in
the machine code). Used where it decides a list (the
rebuild check, the searches), that left runs bit for bit the same; in the
wall projection of every step it did not (on sloped walls the README's
quick draw took another path), so :mod:`jaxdraw.engine.walls` keeps the
reduction.
"""

from __future__ import annotations


def dot(a, b):
    """a . b over the last axis (length 2): [...]."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def norm2(a):
    """|a|^2 over the last axis (length 2): [...]."""
    return dot(a, a)
