"""Calibrating against a user's own CSV files (`calibration.userdata`, `calibrate --data`),
the verdicts that flag a fit not to trust (`calibration.verdicts`) and the plots.

The example files are the paper's Tables 5 and 6 and points on its eq. (3),
so a fit through the reader must give the paper's fits back; the issue's
column (a reduced draw's final column, whose exponential segment the solver
cannot pin down) must be flagged, plotted in full and exit 4.
"""

import dataclasses
import pathlib

import numpy as np
import pytest
from conftest import strict_json

from calibration import castro, cli, column_segments, plots, stochastic_medium, userdata
from calibration import verdicts
from calibration.lm import CalibrationInputError, Status
from calibration.userdata import DataFileError
from jaxdraw.draw import paper as data

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
COLUMN_BOUNDARY = EXAMPLES / "column_boundary.csv"
COLUMN_HEIGHT = EXAMPLES / "column_height.csv"
FINAL_COLUMN = EXAMPLES / "final_column.csv"

# The right side of the final column of a reduced draw (a 40 cm model,
# `jaxdraw draw --scene quick`), as its results folder had it: x from the
# drawpoint axis and height from the drawpoint level, in m. Eq. (3) fitted to
# it gave an exponential amplitude of -2.1e14 +- 1.3e16 and exited 0 (issue 14).
ISSUE_COLUMN = """x [m],height [m]
0.05524,0.008
0.06730,0.024
0.08819,0.040
0.10101,0.056
0.11253,0.072
0.12981,0.088
0.13237,0.104
0.14169,0.120
0.14851,0.136
0.16204,0.152
0.16897,0.168
0.16204,0.184
0.17332,0.200
0.17308,0.216
0.18811,0.232
0.19069,0.248
0.20142,0.264
0.21276,0.280
0.20951,0.296
0.21135,0.312
0.21368,0.328
0.21761,0.344
0.21545,0.360
0.19540,0.376
0.19297,0.392
"""
# The results folder's bounds: the paper's scaled by 40 / 128 cm, and the top.
ISSUE_BOUNDS = "3.54,7.48125,30.23125,42.74"


def _write(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(capsys, argv):
    status = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _json(capsys, argv):
    status, out, err = _run(capsys, [*argv, "--json"])
    assert status == 0, err
    return strict_json(out)


def _same_fit(a, b, skip=("source", "wall_seconds", "thickness")):
    assert {k: v for k, v in a.items() if k not in skip} == \
        {k: v for k, v in b.items() if k not in skip}


# --- the examples give the paper's fits ---------------------------------------


def test_castro_example_is_the_paper_fit(capsys):
    from_file = _json(capsys, ["castro", "--data", COLUMN_HEIGHT])
    from_paper = _json(capsys, ["castro", "--source", "paper"])
    _same_fit(from_file, from_paper)
    assert from_file["source"] == str(COLUMN_HEIGHT) and from_file["thickness"] == 1.0
    assert from_file["points"] == data.CASTRO_DRAWS and from_file["flags"] == []


def test_stochastic_medium_example_is_the_paper_fit(capsys):
    from_file = _json(capsys, ["stochastic-medium", "--data", COLUMN_BOUNDARY])
    from_paper = _json(capsys, ["stochastic-medium"])
    _same_fit(from_file, from_paper)
    assert from_file["H1"] == data.EQUATION_2.H1 and from_file["H0"] == data.EQUATION_2.H0


def test_example_points_are_the_papers_tables():
    boundary = userdata.read_column_boundary(COLUMN_BOUNDARY)
    x, y, H1, H0 = userdata.stochastic_medium_points(boundary)
    np.testing.assert_array_equal(x, data.TABLE_5.x)
    np.testing.assert_array_equal(y, data.TABLE_5.y)
    assert (H1, H0) == (data.EQUATION_2.H1, data.EQUATION_2.H0)
    mass, height = userdata.castro_points(userdata.read_column_heights(COLUMN_HEIGHT))
    np.testing.assert_array_equal(mass, castro.table_6_points()[0])
    np.testing.assert_array_equal(height, castro.table_6_points()[1])


def test_column_segments_example_recovers_eq3(capsys):
    out = _json(capsys, ["column-segments", "--data", FINAL_COLUMN])
    # Points rounded to 0.001 cm: the printed coefficients to ~1e-3 relative.
    for name in column_segments.PARAMETER_NAMES:
        assert out[name] == pytest.approx(getattr(data.EQUATION_3, name), rel=2e-3), name
    assert out["flags"] == [] and out["points"] == 90 and out["unused_points"] == 0
    assert out["bounds"][:3] == list(data.EQUATION_3.bounds[:3])


# --- units and frames ------------------------------------------------------------


def test_units_are_converted_once_to_cm_and_kg_per_metre(tmp_path):
    metres = _write(tmp_path, "mass [g],height [m]\n" + "".join(
        f"{float(m) * 1000 * 0.25!r},{float(h) / 100!r}\n" for m, h in zip(*castro.table_6_points())))
    heights = userdata.read_column_heights(metres, thickness=0.25)
    np.testing.assert_allclose(heights.mass, castro.table_6_points()[0], rtol=1e-15)
    np.testing.assert_allclose(heights.height, castro.table_6_points()[1], rtol=1e-15)
    per_metre = _write(tmp_path, "Accumulated_Mass [KG/M],column_height [mm]\n0,0\n84,230\n",
                       "per_metre.csv")
    heights = userdata.read_column_heights(per_metre)
    np.testing.assert_allclose(heights.height, [0.0, 23.0])
    assert heights.thickness is None
    with pytest.raises(DataFileError, match="per metre of thickness already"):
        userdata.read_column_heights(per_metre, thickness=0.3)


def test_a_lab_model_s_masses_are_divided_by_its_thickness(tmp_path, capsys):
    mass, height = castro.table_6_points()
    lab = _write(tmp_path, "mass [kg],height [cm]\n" + "".join(
        f"{float(m) * 0.5!r},{float(h)!r}\n" for m, h in zip(mass, height)))
    out = _json(capsys, ["castro", "--data", lab, "--thickness", "0.5"])
    reference = castro.fit_table_6()
    np.testing.assert_allclose([out["h0"], out["m_h"], out["c"]], reference.params, rtol=1e-7)
    assert out["thickness"] == 0.5
    status, text, _ = _run(capsys, ["castro", "--data", lab, "--thickness", "0.5"])
    assert status == 0 and "per metre of thickness" in text


def test_heights_from_the_drawpoint_level_are_shifted_by_h0(tmp_path):
    H0 = 2.0
    rows = "".join(f"{float(x)!r},{float(y - H0) / 100!r}\n" for x, y in zip(data.TABLE_5.x, data.TABLE_5.y))
    path = _write(tmp_path, "x [cm],height [m]\n" + rows)
    x, y, H1, h0 = userdata.stochastic_medium_points(userdata.read_column_boundary(path, h0=H0))
    np.testing.assert_allclose(y, data.TABLE_5.y, rtol=1e-14)
    assert h0 == H0 and H1 == pytest.approx(data.TABLE_5.y[0] - H0)
    fit = stochastic_medium.fit(x, y, H1, h0)
    np.testing.assert_allclose(fit.fit.params, stochastic_medium.fit_table_5().fit.params,
                               rtol=1e-7)


# --- bad files fail naming the file, the row and the column ------------------------


@pytest.mark.parametrize("text, row, column, message", [
    ("x [cm],z [cm]\n1,2\n", 1, None, 'no column "y \\[unit\\]" or "height'),
    ("x [cm];y [cm]\n1;2\n", 1, None, "separated by commas"),
    ("x [inch],y [cm]\n1,2\n2,3\n3,4\n", 1, '1 \\("x \\[inch\\]"\\)', "unknown unit"),
    ("x,y [cm]\n1,2\n2,3\n3,4\n", 1, '1 \\("x"\\)', "no unit"),
    ("x [cm],x [m],y [cm]\n1,2,3\n", 1, '2 \\("x \\[m\\]"\\)', "named twice"),
    ("x [cm],y [cm]\n0,9\n1,abc\n2,3\n", 3, '2 \\("y \\[cm\\]"\\)', "'abc' is not a number"),
    ("x [cm],y [cm]\n0,9\nnan,5\n2,3\n", 3, '1 \\("x \\[cm\\]"\\)', "not a finite number"),
    ("x [cm],y [cm]\n0,9\n1,\n2,3\n", 3, '2 \\("y \\[cm\\]"\\)', "empty"),
    ("x [cm],y [cm]\n0,9\n1,5,7\n", 3, None, "3 cells but the header has 2"),
    ("x [cm],y [cm]\n0,9\n-1,5\n2,3\n", 3, '1 \\("x \\[cm\\]"\\)', "negative"),
    ("x [cm],y [cm]\n0,9\n1,5\n", "rows 2-3", "1", "2 data row\\(s\\); eq. \\(1\\)"),
    ("x [cm],y [cm]\n0,9\n1,5\n2,-1\n", 4, '2 \\("y \\[cm\\]"\\)', "lowest point"),
    ("x [cm],y [cm]\n0,9\n1,15\n2,3\n", 3, '1 \\("x \\[cm\\]"\\)', "apex, x = 0"),
    ("x [cm],y [cm],height [cm]\n0,9,5\n", 1, "2 .* and 3 ", "not both"),
])
def test_a_bad_boundary_file_names_row_and_column(tmp_path, text, row, column, message):
    path = _write(tmp_path, text)
    with pytest.raises(DataFileError, match=message) as error:
        userdata.stochastic_medium_points(userdata.read_column_boundary(path))
    assert str(error.value).startswith(f"{path}, {row if isinstance(row, str) else f'row {row}'}")
    assert error.value.row == row
    if column is not None:
        assert error.match(f"column {column}")


@pytest.mark.parametrize("text, row, message", [
    ("mass [kg],height [cm]\n0,0\n84,23\n-1,40\n268,53\n", 4, "negative"),
    ("mass [kg],height [cm]\n0,0\n195,23\n84,40\n268,53\n", 4, "falls from 195 \\(row 3\\) to 84"),
    ("mass [kg],height [cm]\n84,23\n195,40\n268,53\n", "rows 2-4", "eq. \\(4\\) with 3"),
    ("mass [lb],height [cm]\n84,23\n", 1, "unknown unit \\[lb\\]; use one of \\[kg\\]"),
    ("draw,height [cm]\n1,23\n", 1, 'no column "mass'),
])
def test_a_bad_column_height_file_names_row_and_column(tmp_path, text, row, message):
    path = _write(tmp_path, text)
    with pytest.raises(DataFileError, match=message) as error:
        userdata.castro_points(userdata.read_column_heights(path))
    assert error.value.row == row and error.value.path == path


def test_rows_are_lines_of_the_file_with_comments_and_blank_lines(tmp_path):
    path = _write(tmp_path, "\ufeff# a comment\nmass [kg],height [cm]\n\n84,23\n# gap\n95,x\n")
    with pytest.raises(DataFileError, match="row 6, column 2") as error:
        userdata.read_column_heights(path)
    assert error.value.column == '2 ("height [cm]")'


def test_a_missing_file_is_an_input_error(tmp_path, capsys):
    status, out, err = _run(capsys, ["castro", "--data", tmp_path / "none.csv"])
    assert status == 2 and "no such file" in err and out == "" and "Traceback" not in err


def test_the_cli_names_row_and_column_and_exits_2(tmp_path, capsys):
    path = _write(tmp_path, "mass [kg],height [cm]\n84,23\n195,forty\n268,53\n308,60\n")
    status, out, err = _run(capsys, ["castro", "--data", path])
    assert status == 2 and out == ""
    assert f"{path}, row 3, column 2 (\"height [cm]\"): 'forty' is not a number" in err


def test_segments_with_too_few_points_suggest_bounds(tmp_path, capsys):
    path = _write(tmp_path, ISSUE_COLUMN)
    status, _, err = _run(capsys, ["column-segments", "--data", path])
    assert status == 2 and "--bounds" in err and str(path) in err


# --- options ------------------------------------------------------------------------


@pytest.mark.parametrize("argv, message", [
    (["all", "--data", "FILE"], "one fit's points"),
    (["bond-modulus", "--data", "FILE"], "bond-modulus fits the DEM's barrier response"),
    (["castro", "--thickness", "0.3"], "--thickness applies to castro with --data"),
    (["stochastic-medium", "--data", "FILE", "--thickness", "0.3"], "--thickness applies"),
    (["castro", "--data", "FILE", "--h0", "3"], "--h0 applies to stochastic-medium"),
    (["stochastic-medium", "--data", "FILE", "--draw", "3"], "--draw picks a draw"),
    (["stochastic-medium", "--data", "FILE", "--side", "left"], "--side picks the width of the column"),
    (["stochastic-medium", "--side", "left"], "the paper's Table 5 is one column"),
    (["stochastic-medium", "--source", "paper", "--height", "90"], "--height picks a draw"),
])
def test_options_that_do_not_go_together_are_refused_in_words(capsys, argv, message):
    argv = [COLUMN_BOUNDARY if a == "FILE" else a for a in argv]
    status, out, err = _run(capsys, argv)
    assert status == 2 and message in err and out == ""


def test_data_and_source_are_exclusive(capsys):
    status, _, err = _run(capsys, ["castro", "--data", COLUMN_HEIGHT, "--source", "paper"])
    assert status == 2 and "not allowed with argument" in err


def test_bad_option_values_are_usage_errors(capsys):
    for argv in (["castro", "--data", COLUMN_HEIGHT, "--thickness", "0"],
                 ["stochastic-medium", "--data", COLUMN_BOUNDARY, "--h0", "nan"]):
        status, _, err = _run(capsys, argv)
        assert status == 2 and "must be a number" in err


# --- verdicts -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_fit():
    return castro.fit_table_6()


def test_a_good_fit_has_no_flags(good_fit):
    assert verdicts.flags(good_fit, fit="castro") == []


def test_a_fit_that_did_not_converge_is_flagged(good_fit):
    stopped = dataclasses.replace(good_fit, converged=np.bool_(False),
                                  status=np.int32(Status.MAX_ITERATIONS))
    (flag,) = verdicts.flags(stopped, fit="castro")
    assert flag.kind == verdicts.NOT_CONVERGED and flag.parameter is None
    assert "did not converge (maximum iterations reached" in flag.message


@pytest.mark.parametrize("stderr", [60.0, np.inf, np.nan])
def test_a_standard_error_above_the_value_is_flagged(good_fit, stderr):
    loose = dataclasses.replace(good_fit, stderr=np.array([stderr, 1.0, 1e-3]))
    (flag,) = verdicts.flags(loose, fit="castro", part="a part")
    assert (flag.kind, flag.parameter, flag.part) == (verdicts.NOT_IDENTIFIABLE, "h0", "a part")
    assert flag.message.startswith("castro, a part: h0 = 56.26 +- ")
    assert flag.as_record()["kind"] == "not-identifiable"


def test_a_flagged_fit_warns_and_exits_4(monkeypatch, capsys, good_fit):
    stopped = dataclasses.replace(good_fit, converged=np.bool_(False),
                                  status=np.int32(Status.STALLED))
    monkeypatch.setattr(castro, "fit", lambda *a, **k: stopped)
    status, out, _ = _run(capsys, ["castro", "--data", COLUMN_HEIGHT])
    assert status == cli.EXIT_FLAGGED == 4
    assert "\nwarning: castro: the solver did not converge (stalled" in out
    status, out, _ = _run(capsys, ["castro", "--json"])
    assert status == 4 and strict_json(out)["flags"][0]["kind"] == "not-converged"
    # `all` is flagged when any of its fits is.
    status, out, _ = _run(capsys, ["all", "--json"])
    out = strict_json(out)
    assert status == 4 and out["castro"]["flags"] and out["stochastic-medium"]["flags"] == []


def test_the_issue_column_is_flagged(tmp_path, capsys):
    path = _write(tmp_path, ISSUE_COLUMN)
    argv = ["column-segments", "--data", path, "--bounds", ISSUE_BOUNDS]
    status, out, err = _run(capsys, argv)
    assert status == 4, err
    assert any(line.startswith("warning: column-segments, exponential segment: amplitude")
               for line in out.splitlines())
    status, out, _ = _run(capsys, [*argv, "--json"])
    out = strict_json(out)
    assert status == 4 and out["amplitude"] < 0
    assert {f["part"] for f in out["flags"]} >= {"exponential segment"}
    assert {f["parameter"] for f in out["flags"]} >= {"amplitude"}


def test_help_documents_the_exit_status(capsys):
    assert cli.main(["--help"]) == 0
    assert "4 fitted, but a fit is flagged" in " ".join(capsys.readouterr().out.split())


# --- plots --------------------------------------------------------------------------


def _fitted_lines(axes):
    return {line.get_label(): line for line in axes.get_lines()
            if line.get_label().startswith("fit")}


def _inside(axes, line):
    x, y = (np.asarray(v, dtype=float) for v in line.get_data())
    (x0, x1), (y0, y1) = axes.get_xlim(), axes.get_ylim()
    return np.isfinite(x) & np.isfinite(y) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_the_issue_column_plots_every_segment_on_the_data(tmp_path, capsys):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot

    boundary = userdata.read_column_boundary(_write(tmp_path, ISSUE_COLUMN))
    x, y = userdata.final_column_points(boundary)
    bounds = tuple(float(b) for b in ISSUE_BOUNDS.split(","))
    fit = column_segments.fit(x, y, bounds, userdata.line_pivot(boundary))
    assert fit.exponential.value("amplitude") < 0  # the printed form cannot be inverted
    figure, axes = pyplot.subplots()
    try:
        plots.column_segments(axes, x, y, fit)
        lines = _fitted_lines(axes)
        assert set(lines) == {f"fit, {segment}" for segment in column_segments.SEGMENTS}
        for label, line in lines.items():
            assert np.sum(_inside(axes, line)) > 10, label
        span_x, span_y = np.ptp(x), np.ptp(y)
        assert axes.get_xlim() == pytest.approx(
            (x.min() - plots.MARGIN * span_x, x.max() + plots.MARGIN * span_x))
        assert axes.get_ylim() == pytest.approx(
            (y.min() - plots.MARGIN * span_y, y.max() + plots.MARGIN * span_y))
    finally:
        pyplot.close(figure)
    # And through the command, every fit on one figure.
    png = tmp_path / "issue.png"
    status, _, err = _run(capsys, ["column-segments", "--data", tmp_path / "data.csv",
                                   "--bounds", ISSUE_BOUNDS, "--plot", png])
    assert status == 4 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Warning" not in err


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_plots_of_the_examples_draw_every_fit(tmp_path, capsys):
    for fit, path in (("stochastic-medium", COLUMN_BOUNDARY), ("castro", COLUMN_HEIGHT),
                      ("column-segments", FINAL_COLUMN)):
        png = tmp_path / f"{fit}.png"
        status, _, err = _run(capsys, [fit, "--data", path, "--plot", png])
        assert status == 0 and "Warning" not in err and png.stat().st_size > 0, fit


def test_a_curve_outside_the_data_says_so():
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot

    x, y = userdata.final_column_points(userdata.read_column_boundary(FINAL_COLUMN))
    fit = column_segments.fit(x, y)
    # An exponential top that stays near y = 500 cm, far above every point.
    away = dataclasses.replace(fit, exponential=dataclasses.replace(
        fit.exponential, params=np.array([1.0, 1.0, 500.0])))
    figure, axes = pyplot.subplots()
    try:
        plots.column_segments(axes, x, y, away)
        labels = set(_fitted_lines(axes))
        assert labels == {"fit, line", "fit, ellipsoid",
                          "fit, exponential (outside the data's range)"}
        axes.clear()
        heights = userdata.read_column_heights(COLUMN_HEIGHT)
        plots.castro(axes, heights.mass, heights.height, np.array([1e4, 1.0, 1.0]), data.TABLE_7)
        assert axes.get_xlim()[0] < 0 < axes.get_xlim()[1]  # eq. (4)'s origin is kept
    finally:
        pyplot.close(figure)


def test_data_file_errors_are_calibration_input_errors():
    assert issubclass(DataFileError, CalibrationInputError)
