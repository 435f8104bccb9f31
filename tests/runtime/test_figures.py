"""The figure layer (labels, units, formats) and the data of the thesis figures that are maps of the models:
Fig. 6.1 (det A of the VSA-II) and Fig. 7.1 (the trigonometric equation (7.36)). Data, not pixels."""

from __future__ import annotations

import math
import re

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


def _pdf_facts(path):
    """The page width and height [pt] (its MediaBox), the font subtypes, and the count of embedded TrueType
    programs (/FontFile2) of a PDF that matplotlib wrote (its object dictionaries are not compressed)."""
    data = path.read_bytes()
    box = [float(v) for v in re.search(rb"/MediaBox\s*\[\s*([-\d.\s]+)\]", data).group(1).split()]
    subtypes = re.findall(rb"/Subtype\s*/(\w+)", data)
    return box[2] - box[0], box[3] - box[1], subtypes, data.count(b"/FontFile2")


@pytest.mark.parametrize("size, inches", [("one", 3.5), ("two", 7.16)])
def test_pdf_embeds_truetype_fonts_at_the_column_width_with_a_caption_file(tmp_path, size, inches):
    """The journal's checks (IEEE PDF eXpress): no Type 3 fonts, every font embedded as TrueType (/FontFile2, one
    per font: DejaVu Sans and the Computer Modern fonts of the mathtext labels), the page 3.5 in (one column) or
    7.16 in (two columns) wide to within a point; the long description in <figure>.txt beside it."""
    import matplotlib.image

    long = "VSA-II rest-to-rest with a compliant obstacle midway (contact near 2.6 s), no reaction, 10 s: " * 3
    try:
        figures.set_formats(("png", "pdf", "svg"))
        assert figures.set_size(size) == inches
        fig, axes = figures.stacked(2, long + "(Figs. 8.1-8.2).")
        axes[0].plot([0, 1], [0, 1], label=r"$\sigma_d$")
        axes[0].set_ylabel(figures.axis_label("stiffness", "sigma"))
        axes[0].legend()
        figures.log_error(axes[1], [0, 1, 2], [0.0, 1e-13, 1e-3])  # exact zeros at the floor, not dropped
        axes[1].set_ylabel(r"$|q - q_d|$ [rad]")
        paths = figures.save(fig, tmp_path, "fig")
    finally:
        figures.set_formats(("png",))
        figures.set_size("two")
    assert [p.name for p in paths] == ["fig.png", "fig.pdf", "fig.svg", "fig.txt"]
    width, height, subtypes, programs = _pdf_facts(paths[1])
    assert abs(width - 72 * inches) <= 1.0 and height > 72
    assert b"Type3" not in subtypes
    fonts = [t for t in subtypes if t in (b"TrueType", b"CIDFontType2", b"Type1")]
    assert len(fonts) >= 2 and b"Type1" not in fonts and programs == len(fonts)  # each font carries its program
    svg = paths[2].read_text()
    assert "<text" not in svg and "<path" in svg  # SVG text as paths: no font needed where it is shown
    assert matplotlib.image.imread(paths[0]).shape[1] == round(inches * figures.DPI)  # the PNG as wide, 200 dpi
    caption = paths[3].read_text()
    assert caption.startswith(" ".join(long.split())) and "(Figs. 8.1-8.2)" in caption
    assert "(a) stiffness [N m/rad]; (b) $|q - q_d|$ [rad]" in caption
    title = fig._suptitle.get_text()
    assert title == figures.short_title(long + "(Figs. 8.1-8.2).", figures.TITLE_CHARS[size])
    assert len(title) <= figures.TITLE_CHARS[size] and title.endswith("(Figs. 8.1-8.2)")
    with pytest.raises(ValueError, match="png, pdf, svg"):
        figures.set_formats(("jpg",))
    with pytest.raises(ValueError, match="one, two"):
        figures.set_size("three")


def test_pdf_and_svg_are_the_same_bytes_from_run_to_run(tmp_path):
    """No creation date in the PDF, a fixed salt for the SVG's element ids: a rerun writes the same files."""
    try:
        figures.set_formats(("pdf", "svg"))
        for k in (1, 2):
            fig, (a,) = figures.stacked(1, "a run (Fig. 8.1)")
            a.plot([0, 1], [0, 1], label="$q$")
            a.legend()
            (tmp_path / str(k)).mkdir()
            figures.save(fig, tmp_path / str(k), "fig")
    finally:
        figures.set_formats(("png",))
    for name in ("fig.pdf", "fig.svg", "fig.txt"):
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes(), name


@pytest.mark.parametrize("text, limit, title", [
    ("VSA-II, feedback linearization, initial state matched to the reference (thesis Fig. 6.2).", 62,
     "VSA-II, feedback linearization (Fig. 6.2)"),
    ("VSA-II: det A of (6.9) over the deflections theta1 - q and theta2 - q, zero only where theta1 = theta2 "
     "(Fig. 6.1).", 95, "VSA-II: det A of (6.9) over the deflections theta1 - q and theta2 - q (Fig. 6.1)"),
    ("AwAS, gains of Sect. 6.6, +10 deg and +3.2 N m/rad initial errors (Fig. 6.4).", 40,
     "AwAS, gains of Sect. 6.6 (Fig. 6.4)"),
    ("VSA-II at its nominal pre-load, bang-bang 0.05 and 0.02 N m [A]: about 0.48 rad of link motion", 95,
     "VSA-II at its nominal pre-load, bang-bang 0.05 and 0.02 N m"),
    ("Panda to the pose of q_d = Q_START + (0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4) with the PD regulator", 40,
     "Panda to the pose of q_d = Q_START + ..."),  # cut at a word outside the parentheses
])
def test_short_titles_keep_the_head_and_the_thesis_figure(text, limit, title):
    assert figures.short_title(text, limit) == title


def test_zoom_inset_where_contact_and_detection_overlap(tmp_path):
    """Events 1 ms apart on a 5 s axis get an inset that shows both instants apart, with the curves redrawn
    there; events 1 s apart, or a missing detection, get none."""
    t = np.linspace(0, 5, 5001)
    tau = np.where(t >= 2.601, -100 * (t - 2.601), 0.0)
    fig, axes = figures.stacked(2, "a collision")
    for a in axes:
        a.plot(t, tau, label="tau_ext")
        a.axhline(-0.05, **figures.MARKER, label="threshold")
    events = {"contact": 2.601, "detection": 2.602}
    figures.mark_events(axes[0], events)
    inset = figures.zoom_events(axes[0], events)
    assert inset is not None
    lo, hi = inset.get_xlim()
    assert lo < 2.601 < 2.602 < hi and hi - lo < 0.02  # both instants, apart: 1 ms of a window under 20 ms
    xs = [ln.get_xdata()[0] for ln in inset.get_lines() if ln.get_transform() == inset.get_xaxis_transform()]
    assert xs == [2.601, 2.602]
    drawn = [ln for ln in inset.get_lines() if ln.get_transform() == inset.transData]
    assert len(drawn) == 1 and drawn[0].get_xdata().min() <= lo and drawn[0].get_xdata().max() >= hi
    assert inset.get_ylim()[0] < -0.05 < inset.get_ylim()[1]  # the threshold within the zoom
    assert figures.zoom_events(axes[1], {"contact": 2.601, "detection": 3.6}) is None
    assert figures.zoom_events(axes[1], {"contact": 2.601, "detection": None}) is None
    paths = figures.save(fig, tmp_path, "collision")
    assert "Inset: zoom on t = 2.5990-2.6040 s" in paths[-1].read_text() and "1.0 ms apart" in paths[-1].read_text()


def test_study_heat_maps_share_one_colour_scale_and_name_their_units(tmp_path, monkeypatch):
    """The estimation study's MSREP maps: every panel of both modes on one log colour scale (the same unit), the
    scale spanning the medians of all panels; the collision map's two metrics (s, N m) on one scale each; every
    axis label with its unit."""
    import itertools
    from types import SimpleNamespace as NS

    import pyarrow as pa

    from runtime.studies import plots

    rows = list(itertools.product([0.5, 1.0, 2.0], [1024, 4096], [1e-4, 1e-2], [0, 1]))
    ex, counts, noise, rep = map(np.array, zip(*rows))
    residual = 0.1 * 4096 / counts / ex + noise * 100 + rep * 1e-3
    table = pa.table({"excitation": ex, "encoder_counts": counts, "torque_noise": noise, "replicate": rep,
                      "status": ["ok"] * len(rows), "residual_msrep_percent": residual,
                      "sensor_msrep_percent": 0.3 / ex + noise * 10})
    spec = NS(name="estimation_noise", kind="estimation", axes=[NS(name=n) for n in table.column_names[:4]])
    seen = []
    save = figures.save
    monkeypatch.setattr(figures, "save", lambda fig, folder, stem: seen.append(fig) or save(fig, folder, stem))
    paths = plots.plot_study(NS(table=table, folder=tmp_path, spec=spec))
    assert [p.name for p in paths] == ["estimation_msrep.png", "estimation_msrep.txt"]
    (fig,) = seen
    images = [im for a in fig.axes if a.get_label() != "<colorbar>" for im in a.get_images()]
    assert len(images) == 6 and len({(im.norm.vmin, im.norm.vmax) for im in images}) == 1
    medians = np.concatenate([np.ravel(im.get_array()) for im in images])
    assert images[0].norm.vmin == pytest.approx(medians.min()) and images[0].norm.vmax == pytest.approx(medians.max())
    assert medians.min() < 0.2 * medians.max()  # a scale of each panel alone would differ
    assert type(images[0].norm).__name__ == "LogNorm"
    labels = [lab for a in fig.axes for lab in (a.get_xlabel(), a.get_ylabel()) if lab]
    labels.append(fig.get_supxlabel())
    assert "torque_noise [N m]" in labels and "encoder_counts [counts/rev]" in labels
    assert all(re.search(r"\[[^\]]+\]", lab) for lab in labels), labels
    assert "one colour scale over the panels of RESIDUAL MSREP [%] and SENSOR MSREP [%]" in paths[-1].read_text()
    assert plots.axis_label("period") == "period [s]" and plots.axis_label("plant.k") == "plant.k [SI]"
    assert plots.axis_label("threshold_factor") == "threshold_factor [-]" and plots.axis_label("gain") == "gain"


def test_guideline_study_maps_without_a_panel_axis(tmp_path):
    """A Sect. 9.7 guideline sweep (two settings.* axes, no third to split panels by) gets its MSREP maps: one
    column, the first axis along x, every axis named with its unit; before, plot_study drew nothing for it."""
    import itertools
    from types import SimpleNamespace as NS

    import pyarrow as pa

    from runtime.studies import plots

    gain, noise = map(np.array, zip(*itertools.product([10.0, 100.0, 1000.0], [1e-4, 1e-2])))
    table = pa.table({"settings.K_I": gain, "torque_noise": noise, "status": ["ok"] * len(gain),
                      "residual_msrep_percent": 30 / gain + noise, "sensor_msrep_percent": 0.02 + noise})
    spec = NS(name="estimation_residual", kind="estimation", axes=[NS(name="settings.K_I"), NS(name="torque_noise")])
    paths = plots.plot_study(NS(table=table, folder=tmp_path, spec=spec))
    assert [p.name for p in paths] == ["estimation_msrep.png", "estimation_msrep.txt"]
    assert plots.axis_label("settings.K_I") == "settings.K_I [1/s]"


def test_cli_format_and_size_options_and_their_errors(tmp_path, capsys):
    from runtime.__main__ import main

    try:
        assert main(["run", "vsa2_det_A", "--out", str(tmp_path), "--format", "svg,pdf", "--size", "one"]) == 0
    finally:
        figures.set_formats(("png",))
        figures.set_size("two")
    folder = tmp_path / "vsa2_det_A"
    assert {"det_A.svg", "det_A.pdf", "det_A.csv", "det_A.txt"} <= {p.name for p in folder.iterdir()}
    assert not (folder / "det_A.png").exists()
    assert abs(_pdf_facts(folder / "det_A.pdf")[0] - 3.5 * 72) <= 1.0
    assert "(Fig. 6.1)" in (folder / "det_A.txt").read_text()
    with pytest.raises(SystemExit) as exit_:
        main(["run", "vsa2_det_A", "--format", "gif"])
    assert exit_.value.code == 2 and "unknown figure format gif" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["run", "vsa2_det_A", "--size", "three"])
    assert exit_.value.code == 2 and "invalid choice: 'three'" in capsys.readouterr().err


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
