"""What spec.py (parsing) and kernels.py (the kinds' checks and runs) both need: the Spec and Axis records,
SpecError and the size limits. Its own module so that neither imports the other for them (spec.parse calls
kernels.check; kernels imports nothing of spec)."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

INTEGER_AXES = ("encoder_counts", "replicate")
DEFAULT_MAX_MEMORY_GIB = 4.0  # each estimate of spec.memory (a worker's chunk, the design, the table) stays below
MAX_CHUNKS = 100_000  # one Parquet file and one task each


class SpecError(ValueError):
    """A study spec that cannot be run: the message names the spec, the key, the expected form and the fix."""


@dataclass(frozen=True)
class Axis:
    name: str
    lo: float | None = None
    hi: float | None = None
    values: tuple | None = None
    relative: bool = False  # the value is nominal * (1 + u), u in [lo, hi]
    log: bool = False
    points: int | None = None

    def size(self) -> int:
        """The number of grid values (no allocation: the grid itself is built per chunk)."""
        return len(self.values) if self.values is not None else int(self.points)

    def grid(self) -> list[float]:
        if self.values is not None:
            return list(self.values)
        import numpy as np

        pts = np.geomspace(self.lo, self.hi, self.points) if self.log else np.linspace(self.lo, self.hi, self.points)
        return [self._cast(v) for v in pts]

    def at(self, u: float) -> float:
        """The axis value at u in [0, 1): a uniform (or log-uniform) position, or an entry of `values`."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        v = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))) if self.log else \
            self.lo + u * (self.hi - self.lo)
        return self._cast(v)

    def bounds(self) -> tuple[float, float]:
        """The smallest and largest value the axis can take."""
        return (min(self.values), max(self.values)) if self.values is not None else (self.lo, self.hi)

    def _cast(self, v):
        return int(round(v)) if self.name in INTEGER_AXES else float(v)


@dataclass(frozen=True)
class Spec:
    name: str
    kind: str
    model: str
    duration: float
    period: float
    substeps: int
    seed: int
    chunk: int
    method: str
    samples: int
    axes: tuple[Axis, ...]
    metrics: tuple[str, ...]
    template: dict = field(default_factory=dict)
    source: str = ""
    model_hash: str = ""  # the generated model's INPUT_HASH when parsed: results of another model are not resumed

    def digest(self) -> str:
        """What identifies the results and chunk files (all but the source path): a rerun resumes only the same."""
        d = self.as_dict()
        d.pop("source")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "model": self.model, "model_hash": self.model_hash,
                "duration": self.duration, "period": self.period, "substeps": self.substeps, "seed": self.seed,
                "chunk": self.chunk, "method": self.method, "samples": self.samples, "metrics": list(self.metrics),
                "template": self.template, "source": self.source,
                "axes": [{k: v for k, v in a.__dict__.items()} for a in self.axes]}

    @property
    def n_chunks(self) -> int:
        return -(-self.samples // self.chunk)
