"""The figure layer (labels, units, formats) and the data of the thesis figures that are maps of the models:
Fig. 6.1 (det A of the VSA-II) and Fig. 7.1 (the trigonometric equation (7.36)). Data, not pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from runtime.scenarios import figures, thesis_figures
from runtime.simulate import signal_unit, with_unit


@pytest.mark.parametrize("name, label", [
    ("q", "$q$"), ("q_d", "$q_{d}$"), ("sigma", r"$\sigma$"), ("y_sigma", r"$\sigma$"), ("sigma_d", r"$\sigma_{d}$"),
    ("tau1", r"$\tau_{1}$"), ("tau_e1", r"$\tau_{e,1}$"), ("dtheta1", r"$\dot{\theta}_{1}$"), ("dq", r"$\dot{q}$"),
    ("theta_c", r"$\theta_{c}$"), ("q_1", "$q_{1}$"), ("tau_ext", r"$\tau_{\mathrm{ext}}$"),
    ("fbl_on", "fbl_on"),  # not a thesis symbol: the code name stays
])
def test_code_names_become_latex_labels(name, label):
    assert figures.latex(name) == label


@pytest.mark.parametrize("name, unit", [
    ("t", "s"), ("q", "rad"), ("theta_c", "rad"), ("dtheta2", "rad/s"), ("dq_1", "rad/s"), ("tau1", "N m"),
    ("tau_e1_fit_model", "N m"), ("r_e1", "N m"), ("r", "N m"), ("sigma_residual", "N m/rad"), ("y_sigma", "N m/rad"),
    ("phi1_mkkf", "rad"), ("det_A", ""), ("fbl_on", ""),
])
def test_signal_units_by_name(name, unit):
    assert signal_unit(name) == unit
    assert with_unit(name) == (f"{name} [{unit}]" if unit else name)


def test_formats_write_png_at_200_dpi_pdf_and_svg(tmp_path):
    import matplotlib.image

    try:
        figures.set_formats(("png", "pdf", "svg"))
        fig, axes = figures.stacked(2, "a title " * 30)  # wrapped, not cut
        axes[0].plot([0, 1], [0, 1])
        figures.log_error(axes[1], [0, 1, 2], [0.0, 1e-13, 1e-3])  # exact zeros at the floor, not dropped
        paths = figures.save(fig, tmp_path, "fig")
    finally:
        figures.set_formats(("png",))
    assert [p.suffix for p in paths] == [".png", ".pdf", ".svg"] and all(p.stat().st_size > 0 for p in paths)
    height, width = matplotlib.image.imread(paths[0]).shape[:2]
    assert width >= 6.0 * figures.DPI  # 6.4 in wide at 200 dpi, less what the tight box trims
    assert paths[1].read_bytes().startswith(b"%PDF") and b"<svg" in paths[2].read_bytes()[:500]
    with pytest.raises(ValueError, match="png, pdf, svg"):
        figures.set_formats(("jpg",))


def test_cli_format_option_and_its_error(tmp_path, capsys):
    from runtime.__main__ import main

    try:
        assert main(["run", "vsa2_det_A", "--out", str(tmp_path), "--format", "svg,pdf"]) == 0
    finally:
        figures.set_formats(("png",))
    assert {"det_A.svg", "det_A.pdf", "det_A.csv"} <= {p.name for p in (tmp_path / "vsa2_det_A").iterdir()}
    assert not (tmp_path / "vsa2_det_A" / "det_A.png").exists()
    with pytest.raises(SystemExit) as exit_:
        main(["run", "vsa2_det_A", "--format", "gif"])
    assert exit_.value.code == 2 and "unknown figure format gif" in capsys.readouterr().err


def test_det_A_map_is_zero_only_on_theta1_equal_theta2():
    """Fig. 6.1: det A = (sigma_1 d sigma_2/d theta_2 - sigma_2 d sigma_1/d theta_1)/(M B^2) (6.9): swapping the
    motors swaps the columns of A, so the map is antisymmetric; it vanishes on the diagonal and nowhere else."""
    m = thesis_figures.det_A_map(n=25)
    D1, D2 = np.meshgrid(m.d1, m.d2, indexing="ij")
    scale = np.abs(m.det).max()
    np.testing.assert_allclose(m.det, -m.det.T, atol=1e-12 * scale)
    assert np.abs(m.det[np.isclose(D1, D2)]).max() <= 1e-12 * scale
    assert np.abs(m.det[np.abs(D1 - D2) > 0.05]).min() > 0
    assert np.all(m.det[D1 < D2 - 0.05] > 0) and np.all(m.det[D1 > D2 + 0.05] < 0)
    metrics = m.metrics()
    assert metrics["det_A_on_diagonal_max_abs"] <= 1e-12 * metrics["det_A_max_abs"]


def test_trig_equation_7_36_roots_are_the_crossings_of_its_curve():
    """Fig. 7.1: the closed-form roots lie on the level a1/(K R), they are the only two crossings of the curve over
    [0, 2 pi) (sigma_t in (2K, 4K)), and the closed form equals Newton."""
    r = thesis_figures.trig_equation()
    assert (r.K, r.K_c) == (0.1, 0.5) and 2 * r.K < r.sigma_t < 4 * r.K
    np.testing.assert_allclose(thesis_figures.trig_lhs(r.roots, r.K, r.sigma_t), r.level, rtol=1e-12)
    crossings = np.flatnonzero(np.diff(np.sign(r.lhs - r.level)) != 0)
    assert len(crossings) == 2
    assert sorted(r.roots) == pytest.approx(sorted(r.alpha[crossings]), abs=r.alpha[1] - r.alpha[0])
    assert np.abs(r.x0_closed - r.x0_newton).max() <= 1e-12
    phi10, phi20 = r.R * math.cos(r.roots[0]), r.R * math.sin(r.roots[0])
    assert r.K * (phi10 + phi20) + r.K_c * (phi10**3 + phi20**3) == pytest.approx(r.a1, rel=1e-12)  # (7.34)


def test_register_adds_a_scenario_and_refuses_a_taken_name(monkeypatch):
    """The registry is a plain dict; register() is how another module of scenarios plugs in."""
    from runtime import scenarios

    monkeypatch.setattr(scenarios, "SCENARIOS", dict(scenarios.SCENARIOS))

    def my_scenario():
        """A user scenario."""

    scenarios.register(my_scenario)
    assert scenarios.SCENARIOS["my_scenario"].description == "A user scenario."
    with pytest.raises(ValueError, match="'my_scenario' is registered already"):
        scenarios.register(my_scenario)


def test_cli_lists_and_runs_without_matplotlib(tmp_path):
    """matplotlib (the `plot` extra) is needed for figures only: list and run --no-plots work without it."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from runtime.__main__ import main\n"
            f"sys.exit(main(['list']) or main(['run', 'vsa2_det_A', '--no-plots', '--out', {str(tmp_path)!r}]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[2], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "vsa2_det_A" / "metrics.json").exists()
