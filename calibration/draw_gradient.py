"""Where derivatives through a rollout are informative, per fitted parameter, and why the draw's fit does not use them.

The criterion (one place: the benchmark, the tests and the wording below use it)
  A derivative g_AD of an observable after H steps, taken through the
  rollout (forward mode, ``jax.jvp``), is compared with finite differences
  of the same rollout at a relative step h above round-off (1e-6 in
  float64): the central (f(p + h) - f(p - h)) / 2h and the one-sided
  (f(p + h) - f(p)) / h, (f(p) - f(p - h)) / h. Where the rollout has a kink
  (a contact that came to rest on its Coulomb or rolling limit) its
  derivative is one-sided, so the disagreement is taken against the nearest
  of the three::

      disagreement = min_FD |g_AD - g_FD| / max(|g_AD|, |g_FD|)

  AD and the differences agree at H where the disagreement is below
  ``AGREE`` (10 %). The informative horizon is the longest H at which they
  agree at every step of the last tenth of it, [H - floor(H / 10), H]: a
  chance crossing of two diverging curves at a single step does not count.

The measurements (``HORIZONS``)
  ``benchmarks/gradient_horizon.py`` measured them (docs/gradient_horizon.md,
  float64): the ore's friction and rolling resistance on a 50-disk hopper
  discharge (observables: the drawn mass and the mean height), the bond
  modulus on the reduced barrier of ``calibrate bond-modulus`` carrying a
  settling fill of waste disks (observables: the barrier's mean sag and the
  fill's mean height). The first number a draw gives comes one draw after
  the opening, ``FIRST_OBSERVABLE`` seconds (the quick scene's draw
  interval); every measured horizon is a few per cent of it or less, so
  ``calibrate draw`` does not use derivatives through the rollout.
  ``calibrate bond-modulus`` does: its fill is a lumped load, the rollout has
  no contacts, and forward mode agrees with differences over its whole
  loading.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from jaxdraw.draw import scenes

__all__ = ["AGREE", "FD_STEP", "FIRST_OBSERVABLE", "QUICK_DT", "Horizon", "HORIZONS", "disagreement",
           "local_disagreement", "informative_horizon", "refusal"]

AGREE = 0.10  # AD and a difference agree where they differ by less than this, relative
FD_STEP = 1e-6  # relative step of the differences in float64: above round-off, below the kinks' reach
WINDOW = 0.1  # agreement must hold over the last tenth of the horizon
FIRST_OBSERVABLE = scenes.quick_setup().draw_interval  # [s] one draw of the quick scene
QUICK_DT = 7.740e-5  # [s] the quick draw's step: 0.8 of its critical estimate, rounded to whole steps per output
# interval (benchmarks/gradient_horizon.py quick_dt)


def disagreement(a, b):
    """|a - b| / max(|a|, |b|) elementwise (0 where both are 0)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    scale = np.maximum(np.abs(a), np.abs(b))
    return np.where(scale > 0, np.abs(a - b) / np.where(scale > 0, scale, 1.0), 0.0)


def local_disagreement(ad, central, forward, backward):
    """The disagreement of AD with the nearest of the three differences (module docstring)."""
    return np.minimum(disagreement(ad, central), np.minimum(disagreement(ad, forward), disagreement(ad, backward)))


def informative_horizon(disagree, agree: float = AGREE, window: float = WINDOW) -> int:
    """The longest H [steps] at which AD agrees at every step of [H - floor(window H), H].

    Args:
      disagree: [n] the disagreement after 1, 2, ..., n steps.

    Returns:
      H (1 <= H <= n), or 0 where they never agree.
    """
    bad = np.concatenate([[0], np.cumsum(~(np.asarray(disagree) < agree))])  # bad[k]: failures in steps 1..k
    H = np.arange(1, len(bad))
    start = H - np.floor(window * H).astype(int)  # first step of the window, 1-based
    ok = bad[H] - bad[start - 1] == 0
    return int(H[ok].max()) if ok.any() else 0


@dataclasses.dataclass(frozen=True)
class Horizon:
    """A measured informative horizon: the shortest over the observables named.

    steps, ms: H in the scene's steps and in simulated ms; scene: where it was
    measured; observables: what was observed; section: docs/gradient_horizon.md's
    section with the numbers.
    """

    steps: int
    ms: float
    scene: str
    observables: str
    section: str

    @property
    def share_of_draw(self) -> float:
        """H as a fraction of the draw's first observable (one draw, FIRST_OBSERVABLE s)."""
        return self.ms * 1e-3 / FIRST_OBSERVABLE

    @property
    def quick_steps(self) -> int:
        """H in steps of the quick scene."""
        return int(round(self.ms * 1e-3 / QUICK_DT))


# Written from docs/gradient_horizon.md (benchmarks/gradient_horizon.py, defaults).
HORIZONS = {
    "ore.friction": Horizon(702, 18.2, "50-disk hopper discharge", "drawn mass, mean height",
                            "Summary; hopper: d(mean height) / d(friction)"),
    "ore.rolling_resistance": Horizon(748, 19.4, "50-disk hopper discharge", "drawn mass, mean height",
                                      "Summary; hopper: d(drawn mass) / d(rolling_resistance)"),
    "bond_modulus": Horizon(1595, 39.1, "reduced barrier under a settling fill of waste disks",
                            "barrier sag, fill height", "Summary; barrier: d(sag) / d(bond_modulus)"),
}
DOC = "docs/gradient_horizon.md"


def refusal(names: Sequence[str]) -> str:
    """Why ``calibrate draw --method gradient`` is not used for ``names``, one sentence per name.

    Each measured name quotes its informative horizon (``HORIZONS``) against the
    draw's first observable; the bond modulus also names the command that does
    fit it by AD. A name without a measurement says so.
    """
    lines = [f"--method gradient is not used for the draw: its first observable comes one draw "
             f"({FIRST_OBSERVABLE:g} s, about {FIRST_OBSERVABLE / QUICK_DT:,.0f} steps of the quick scene) after "
             f"the opening, and derivatives through the rollout agree with finite differences (to {AGREE:.0%}) "
             f"only over far shorter horizons ({DOC}):"]
    for name in names:
        full = scenes.PARAMETER_ALIASES.get(name, name)
        h = HORIZONS.get(full)
        if h is None:
            lines.append(f"- {name}: no horizon measured; the measured ones are all below "
                         f"{max(x.ms for x in HORIZONS.values()):.0f} ms, and nothing suggests this one is longer")
            continue
        line = (f"- {name}: at most {h.steps} steps ({h.ms:.1f} ms, {h.share_of_draw:.1%} of one draw) on the "
                f"{h.scene} ({h.observables}; section '{h.section}')")
        if full == "bond_modulus":
            line += ("; `calibrate bond-modulus` fits it by AD (forward mode) on its reduced barrier, whose fill "
                     "is a lumped load without contacts, where AD agrees over the whole loading")
        lines.append(line)
    lines.append("Use --method lm (ensemble finite differences with common random numbers) or --method sweep.")
    return "\n".join(lines)
