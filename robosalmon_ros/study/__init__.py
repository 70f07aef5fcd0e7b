"""Studies: many scenarios as one run, in parallel (README, "Studies").

``run(study, out=None, workers=None, scheduler=None, resume=False)`` runs a study and returns
its results as a pandas DataFrame; ``simulate(scenario)`` runs one scenario mapping and
returns its trajectory and summary.
"""

from robosalmon_ros.study.run import run
from robosalmon_ros.study.worker import simulate

__all__ = ['run', 'simulate']
