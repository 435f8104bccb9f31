"""Studies at scale: parameter sweeps and Monte Carlo runs of a closed-loop template on Dask.

    from runtime import studies
    spec = studies.load("fbl_robustness")          # a built-in study, or a path to a TOML spec (spec.py)
    result = studies.run(spec, "out/fbl")          # LocalCluster, one worker process per core
    result.table                                   # pyarrow.Table: one row per sample, inputs and metrics

or `python -m runtime sweep SPEC [--out DIR] [--scheduler synchronous|tcp://host:port] [--workers N]`.
"""

from .engine import StudyResult, load_table, run
from .spec import Spec, SpecError, builtin, load, parse

__all__ = ["Spec", "SpecError", "StudyResult", "builtin", "load", "load_table", "parse", "run"]
