"""The thesis' results as runs (the scenarios), their registry, outputs and CLI, apart from the library.

Modules: tracking (Sect. 6.6), gravity (ch. 7), collision (ch. 8), estimation (ch. 9), arms (multi-dof),
figures (the figure layer), cli (`python -m runtime list | run | demo`). Each scenario builds its model,
references, controller and initial state from parameters.md and returns a SimulationResult, named runs, or a
report with .write() (chapter 9, arms, thesis figures); run() writes <out>/<name>/{trajectory.csv or <run>.csv,
figures, metrics.json}. SCENARIOS is a plain dict name -> Scenario; register() adds functions to it (another
module of scenarios can call it when imported).
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import generated

from . import arms
from . import collision as col
from . import estimation as es
from . import gravity as gs
from . import mujoco_scenes as mjs
from . import panda
from . import thesis_figures as tf
from . import tracking as tr
from ..simulate import SimulationResult


FORMATS = ("png", "pdf", "svg")  # figure formats (figures.set_formats); here so that the CLI needs no matplotlib


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    build: Callable[[], SimulationResult | dict[str, SimulationResult]]  # one run, or named runs to compare


def scenario(fn: Callable) -> Scenario:
    """A scenario from a function: its name, and its docstring as the description."""
    return Scenario(fn.__name__, " ".join(fn.__doc__.split()), fn)


SCENARIOS: dict[str, Scenario] = {
    fn.__name__: scenario(fn)
    for fn in (
        tf.vsa2_det_A, tr.vsa2_fbl_matched, tr.vsa2_fbl_unmatched, tr.vsa2_fbl_sampled, tr.awas_fbl_unmatched,
        tr.saft_cubic_tracking,
        tf.avsa_cubic_trig_equation,
        gs.gravity_saft_elastic, gs.gravity_saft_cubic, gs.gravity_avsa_cubic, gs.gravity_vsa2, gs.gravity_awas,
        gs.pd_regulator_K01, gs.pd_regulator_K05,
        col.vsa2_collision, col.vsa2_collision_bounces, col.vsa2_collision_reaction, col.saft_elastic_collision,
        col.saft_elastic_collision_reaction, col.awas_collision, col.awas_collision_reaction,
        es.vsa2_estimation, es.awas_estimation, es.vsa2_estimated_fbl, es.vsa2_estimated_fbl_printed,
        es.vsa2_estimation_printed, es.awas_estimation_printed,
        es.vsa2_encoder_sweep, es.awas_encoder_sweep, es.awas_stability_factor, es.vsa2_encoder_offsets,
        *arms.REPORTS, *panda.REPORTS, *mjs.SCENES,
    )
}


def register(*functions: Callable) -> None:
    """Add scenario functions (name and description from the function) to SCENARIOS; a name taken is refused."""
    for fn in functions:
        if fn.__name__ in SCENARIOS:
            raise ValueError(f"scenario {fn.__name__!r} is registered already; give the function another name")
        SCENARIOS[fn.__name__] = scenario(fn)


DEMO = ("vsa2_fbl_matched", "vsa2_fbl_unmatched", "vsa2_fbl_sampled", "gravity_vsa2", "vsa2_collision_reaction",
        "vsa2_estimation")


def metrics(result: SimulationResult) -> dict:
    """Max and final tracking errors, max torque, min |det A| along the run, wall time."""
    f = generated.load(result.model)
    out = {"model": result.model, "mode": result.info["mode"], "duration_s": float(result.time[-1]),
           "wall_time_s": result.info["wall_time_s"]}
    if result.references is not None:
        eq = result["q"] - result["q_d"]
        out["q_error_max_rad"], out["q_error_final_rad"] = float(np.abs(eq).max()), float(abs(eq[-1]))
        if "sigma" in result.output_names:
            es = (result["y_sigma"] - result["sigma_d"]) / result["sigma_d"]
            out["sigma_rel_error_max"], out["sigma_rel_error_final"] = float(np.abs(es).max()), float(abs(es[-1]))
    out["torque_max_Nm"] = {u: float(np.nanmax(np.abs(result[u]))) for u in result.input_names}
    A = f.batch("decoupling_matrix", result.states)
    out["det_A_min_abs"] = float(np.abs(np.linalg.det(A)).min())
    for key in ("saturation", "rhs_evaluations"):
        if key in result.info:
            out[key] = result.info[key]
    return out


def runs_metrics(runs: dict[str, SimulationResult]) -> dict:
    """Metrics of named runs: a collision (contact metrics), or loaded runs against their gravity-free twin (q
    and sigma errors). The PD regulator's runs are a PDComparison with its own metrics (gravity.py)."""
    out: dict = {}
    if "collision" in runs:
        r = runs["collision"]
        out.update(model=r.model, **r.info["contact"], torque_max_Nm=float(np.nanmax(np.abs(r.inputs))),
                   wall_time_s=r.info["wall_time_s"])
        return out
    free = runs["gravity_free"]
    out["model"] = free.model
    for name, r in runs.items():
        if name == "gravity_free":
            continue
        out[f"{name}_q_error_max_rad"] = float(np.abs(r["q"] - free["q"]).max())
        if "sigma" in r.output_names:
            out[f"{name}_sigma_rel_error_max"] = float((np.abs(r["y_sigma"] - free["y_sigma"]) / free["y_sigma"]).max())
        out[f"{name}_motor_difference_max_rad"] = float(np.abs(r.states[:, 1] - free.states[:, 1]).max())
        out[f"{name}_torque_max_Nm"] = float(np.abs(r.inputs).max())
        out[f"{name}_wall_time_s"] = r.info["wall_time_s"]
    out["gravity_free_q_range_rad"] = float(np.ptp(free["q"]))
    if "sigma" in free.output_names:
        out["gravity_free_sigma_range"] = [float(free["y_sigma"].min()), float(free["y_sigma"].max())]
    return out


def writable_folder(path: str | Path) -> Path:
    """`path` as a directory that files can be written into, created if missing; an OSError that names it
    (and the file in the way) otherwise."""
    path = Path(path)
    blocker = next((a for a in (path, *path.parents) if a.exists() and not a.is_dir()), None)
    if blocker == path:
        raise NotADirectoryError(f"{path} is a file, not a directory; give a directory (it is created if missing)")
    if blocker is not None:
        raise NotADirectoryError(f"{blocker} is a file, so no directory {path} can be made under it; give another "
                                 "directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        raise type(exc)(f"{path} is not writable ({exc.strerror}); give a directory you can write to") from None
    return path


def run(name: str, out_dir: str | Path = "out", plots: bool = True) -> tuple[SimulationResult, dict, Path]:
    """Run a scenario and write trajectory.csv, metrics.json and the plots into out_dir/name (checked to be
    writable before the scenario runs)."""
    try:
        scenario = SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; scenarios: {', '.join(SCENARIOS)}") from None
    t0 = time.perf_counter()
    folder = writable_folder(Path(out_dir) / name)
    built = scenario.build()
    if hasattr(built, "write"):  # a report that writes its own CSV and plots (chapter 9, arms)
        m, paths = built.write(folder, plots, scenario.description)
        m.update(scenario=name, description=scenario.description, total_time_s=time.perf_counter() - t0,
                 plots=[str(p) for p in paths])
        (folder / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
        return built, m, folder
    if isinstance(built, dict):  # named runs compared with each other (chapter 7)
        for run_name, r in built.items():
            r.to_csv(folder / f"{run_name}.csv")
        m = runs_metrics(built)
        result = next(iter(built.values()))
    else:
        result = built
        f = generated.load(result.model)
        flex = f.batch("flexibility_torque", result.states)
        names = f.module.FLEXIBILITY
        result.to_csv(folder / "trajectory.csv", {n: flex[:, i] for i, n in enumerate(names)})
        m = metrics(result)
    m["scenario"], m["description"] = name, scenario.description
    m["total_time_s"] = time.perf_counter() - t0
    if plots:
        from . import figures as pl

        paths = (pl.plot_runs(built, folder, title=scenario.description) if isinstance(built, dict)
                 else pl.plot_tracking(result, flex, names, folder, title=scenario.description))
        m["plots"] = [str(p) for p in paths]
    (folder / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return result, m, folder
