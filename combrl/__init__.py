"""combrl: combinatorially hard long-horizon RL tasks in MuJoCo, with classical planners beside the learners.

The toolkit's four layers are subpackages, imported one way only (``envs ← planners ← rl ← evaluation``):

* :mod:`combrl.envs` — the tasks (PointTSP, TimedTSP, ColourMatch): instances, MuJoCo world, rules, and
  single and batched Gymnasium envs (``import combrl.envs`` registers ``combrl/<Task>-v0``);
* :mod:`combrl.planners` — the solvers (exact programmes, OR-Tools, python-tsp, colour search) and the
  robot's side (travel models, certified bounds, the scripted controller);
* :mod:`combrl.rl` — PPO / PPO-VD, the hierarchical methods and the training loop (imports torch);
* :mod:`combrl.evaluation` — the protocol's runner, the best-known store, statistics, figures, reports.

``combrl.cli`` is the command line (``combrl`` or ``python -m combrl``). Importing ``combrl`` itself
loads none of the layers.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("combrl")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"
