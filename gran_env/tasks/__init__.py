"""Pluggable tasks: what the bed looks like, where it should end up, and what counts as progress.

A task shapes the bed at every reset, sets the target height field the observation shows, and
measures the site after every env step to turn the change into reward terms. Each is selected
by ``ExcavationConfig.task`` (:data:`TASKS`) and registered under its own env id.
"""

from gran_env.tasks.base import MASS_GRID, MASS_PLACES, MapGrid, Task, mass_parts, nominal_load
from gran_env.tasks.dump import DumpTask
from gran_env.tasks.level import LevelTask
from gran_env.tasks.trench import TrenchTask

#: The tasks by ``ExcavationConfig.task`` name.
TASKS: dict[str, type[Task]] = {t.name: t for t in (DumpTask, TrenchTask, LevelTask)}

__all__ = ["MASS_GRID", "MASS_PLACES", "TASKS", "DumpTask", "LevelTask", "MapGrid", "Task", "TrenchTask",
           "mass_parts", "nominal_load"]
