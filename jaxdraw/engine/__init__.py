"""The engine: a general 2D DEM that knows nothing of the paper or its draw.

Modules, one physical idea each: ``materials`` (material tables, series
stiffness), ``contact`` (the contact law), ``integrate`` (leapfrog, damping,
critical time step), ``walls``, ``neighbors`` (cell and Verlet lists),
``bonds`` (parallel bonds), ``sinks``, ``particles`` (disk mass and inertia),
``vec2`` (planar dot products written out),
``state`` (the pytrees a step carries), ``scene`` and ``scenefile`` (what a
scene is, and its TOML reader), ``packing`` (random disks), ``viscous``
(mass-proportional damping of a step).

Building and running a scene: ``model`` (``build``: the static model, the
parameters, the initial state), ``interactions`` (pair, wall and bond forces),
``lists`` (neighbour-list rebuilds and growth), ``step`` (the step factory),
``energy``, ``rollout`` (scans of the step), ``edit`` (spawn, remove, complete
a state), ``runner`` (the host loop); ``simulate`` is their public face.
Around them: ``archive`` (objects as data, for checkpoints), ``throughput``
(particle-steps per second), ``compile_cache`` (JAX's persistent cache).

Nothing here imports :mod:`jaxdraw.draw`, :mod:`jaxdraw.cli` or
:mod:`calibration`; ``tests/test_layers.py`` checks it.

Importing the engine turns on JAX's 64-bit mode, so that a run can choose
float32 or float64 (every array the engine makes has the run's dtype). It does
so without importing JAX, which takes seconds: reading and checking a scene
file (``scenefile``, ``scene``, ``packing``, ``pairs``) needs none, so a
mistake in one is reported at once.
"""

from jaxdraw._x64 import enable_x64

enable_x64()
