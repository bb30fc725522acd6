"""Extreme numbers, property-based (hypothesis): every numeric value of a geometry file and of every
command's numeric options, driven with huge, tiny, subnormal, negative, zero, NaN and infinite
values, gives exit 0, 1 or 2; on 2 exactly one line on stderr; never a traceback or a Python
warning; and every call returns within CALL_SECONDS (an alarm, a bound on hanging, not a measure
of speed).  The commands run in this process (their ``main``) so that many examples stay cheap;
the default tier runs a few dozen examples per property, the thorough tier many more.
"""

import contextlib
import io
import math
import signal
import tomllib
import warnings

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from derive import geometry
from derive.commands import cli
from derive.conventions import ranges
from tests.conftest import ROOT

CALL_SECONDS = 20  # generous: the slowest in-range call here (a short simulate) takes ~1 s
WRIST = ROOT / "derive" / "geometries" / "tricept_hp1_wrist.toml"
QUICK = settings(
    max_examples=25, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)
THOROUGH = settings(max_examples=400, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

# the values a user (or a fuzzer) writes that break naive code, beside arbitrary floats
EXTREMES = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-300,
    -1e-300,
    5e-324,
    1e-7,
    1e6,
    1.0000001e6,
    1e7,
    1e12,
    1e100,
    1e300,
    -1e300,
    1.7976931348623157e308,
    math.nan,
    math.inf,
    -math.inf,
    1e-20,
    3600.0,
    3601.0,
    89.999,
    90.0,
]
NUMBERS = st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=True, allow_infinity=True))


class _Hung(Exception):
    pass


@contextlib.contextmanager
def time_bound(seconds=CALL_SECONDS):
    """Fail a call that does not return within ``seconds`` (SIGALRM; the tests run in the main thread)."""

    def ring(signum, frame):
        raise _Hung(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, ring)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_main(argv):
    """(exit status, stdout, stderr) of ``python -m derive ARGV`` run in this process, with every Python
    warning recorded as a failure."""
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, time_bound():
        warnings.simplefilter("always")
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = cli.main([str(a) for a in argv])
            except SystemExit as exc:  # argparse
                status = exc.code
    assert not caught, [str(w.message) for w in caught]
    return status, out.getvalue(), err.getvalue()


def assert_well_behaved(status, err, what):
    assert status in (0, 1, 2), (what, status, err)
    assert "Traceback" not in err and "Warning" not in err, (what, err)
    if status == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (what, err)


# --- the geometry file --------------------------------------------------------------------


def _seed() -> dict:
    """The whole machine with [legs] offsets and a base given by points: every kind of key."""
    data = tomllib.loads(WRIST.read_text())
    data["base"] = {"points": [list(p) for p in geometry.equilateral_points(600.0)]}
    data["legs"] = {"offset": [1.5, -2.25, 0.75]}
    data["tool"]["rotation"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    return data


def _paths(node, prefix=()):
    """Every numeric leaf of a parsed TOML document, as a key path."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))
    elif isinstance(node, float | int) and not isinstance(node, bool):
        yield prefix


SEED = _seed()
PATHS = list(_paths(SEED))


def _replace(data, path, value):
    import copy

    out = copy.deepcopy(data)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


def _toml(value) -> str:
    """A small TOML writer for the seed's shapes (floats, lists, inline tables)."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"


def write_geometry(data, path):
    lines = [f"name = {_toml(data['name'])}"]
    for section, table in data.items():
        if section != "name":
            lines += [f"[{section}]", *(f"{k} = {_toml(v)}" for k, v in table.items())]
    path.write_text("\n".join(lines) + "\n")


def test_the_seed_is_valid_and_its_paths_cover_every_section(tmp_path):
    write_geometry(SEED, tmp_path / "seed.toml")
    geo = geometry.load(tmp_path / "seed.toml")
    assert geo.wrist is not None and geo.tool is not None and any(geo.leg_offsets) and not geo.equilateral
    assert {p[0] for p in PATHS} == {"base", "platform", "workspace", "legs", "wrist", "tool", "dynamics"}


def _loader_property(path, value):
    data = _replace(SEED, path, value)
    with warnings.catch_warnings(record=True) as caught, time_bound():
        warnings.simplefilter("always")
        try:
            geometry.from_dict(data, "g.toml")
        except geometry.GeometryError as exc:
            assert "\n" not in str(exc) and exc.key, str(exc)
    assert not caught, [str(w.message) for w in caught]


@QUICK
@given(st.sampled_from(PATHS), NUMBERS)
def test_geometry_loader_on_extreme_values(path, value):
    _loader_property(path, value)


@pytest.mark.thorough
@THOROUGH
@given(st.sampled_from(PATHS), NUMBERS)
def test_geometry_loader_on_extreme_values_thorough(path, value):
    _loader_property(path, value)


@settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(st.sampled_from(PATHS), NUMBERS)
def test_geometry_file_through_the_command_line(tmp_path, path, value):
    """The file through `python -m derive table1`: refused in one line naming the key, or accepted
    and then refused for the empty output folder, in one line too."""
    write_geometry(_replace(SEED, path, value), tmp_path / "g.toml")
    (tmp_path / "empty").mkdir(exist_ok=True)
    status, _, err = run_main(["table1", "--geometry", tmp_path / "g.toml", "--out", tmp_path / "empty"])
    assert_well_behaved(status, err, (path, value))
    assert status == 2


@pytest.mark.parametrize(
    "value, key",
    [
        (1e300, "workspace.r[1]"),
        (1e12, "base.points[0][0]"),
        (1e-300, "legs.offset[0]"),
        (1e7, "tool.position[2]"),
        (4000.0, "wrist.axes[0].limits_deg[1]"),
        (15.0, "tool.rotation[0][0]"),
        (1e-30, "wrist.axes[1].direction[0]"),
    ],
)
def test_the_message_names_the_key_and_the_range(value, key):
    path = {
        "workspace.r[1]": ("workspace", "r", 1),
        "base.points[0][0]": ("base", "points", 0, 0),
        "legs.offset[0]": ("legs", "offset", 0),
        "tool.position[2]": ("tool", "position", 2),
        "wrist.axes[0].limits_deg[1]": ("wrist", "axes", 0, "limits_deg", 1),
        "tool.rotation[0][0]": ("tool", "rotation", 0, 0),
        "wrist.axes[1].direction[0]": ("wrist", "axes", 1, "direction", 0),
    }[key]
    with pytest.raises(geometry.GeometryError) as info:
        geometry.from_dict(_replace(SEED, path, value))
    assert info.value.key == key and "meaningful in double" in info.value.problem, str(info.value)


def test_a_far_point_is_refused_by_its_range_not_called_coincident():
    """A base point at 1e12 mm beside points 1039 mm apart: the range, not a false 'coincide'."""
    data = _replace(SEED, ("base", "points", 0, 0), 1e12)
    with pytest.raises(geometry.GeometryError) as info:
        geometry.from_dict(data)
    assert "coincide" not in str(info.value) and "1e+06 mm" in str(info.value)


def test_a_sliver_below_the_resolution_is_refused_naming_it():
    """Platform points 1e-3 mm apart under a 1530 mm workspace: below 1e-6 of the largest length."""
    data = _replace(SEED, ("platform",), {"points": [[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0], [0.0, 50.0, 0.0]]})
    with pytest.raises(geometry.GeometryError) as info:
        geometry.from_dict(data)
    assert info.value.key == "platform.points" and "10 significant digits" in info.value.problem


def test_every_range_states_itself():
    for kind, rng in ranges.RANGES.items():
        assert rng.text() and rng.contains(rng.hi) and not rng.contains(math.nan), kind
        assert not rng.contains(rng.hi * 2 + 1), kind


# --- the commands' numeric options ----------------------------------------------------------


def _number_text(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


INTS = st.one_of(
    st.integers(max_value=3),
    st.integers(min_value=10**6, max_value=10**30),
    st.sampled_from(["1e300", "nan", "inf", "-1", "0", "2.5"]),
)

# (command line with {} for the value, strategy): the geometry and output folder default to the HP1
# and generated/ (the commit's own output), other options keep each call short; optimize's --toml is
# a file of the user's, which it refuses after checking the options and before solving
OPTIONS = {
    "dk --q": (["dk", "--q={},1500,1500"], NUMBERS),
    "dk --q all": (["dk", "--q={0},{0},{0}"], NUMBERS),
    "simulate --gain": (["simulate", "--t-end", "0.01", "--gain", "{}"], NUMBERS),
    "simulate --dt": (["simulate", "--t-end", "0.5", "--dt", "{}"], NUMBERS),
    "simulate --t-end": (["simulate", "--dt", "0.01", "--t-end", "{}"], NUMBERS),
    "simulate --p0": (["simulate", "--t-end", "0.01", "--p0={},0,1479.6"], NUMBERS),
    "optimize --stroke": (["optimize", "--toml", "{foreign}", "--stroke={},2000"], NUMBERS),
    "optimize --side-bounds": (["optimize", "--toml", "{foreign}", "--side-bounds=0.5,{}"], NUMBERS),
    "optimize --min-radial-force-ratio": (["optimize", "--toml", "{foreign}", "--min-radial-force-ratio={}"], NUMBERS),
    "optimize --grid": (["optimize", "--toml", "{foreign}", "--grid=5,{},6"], INTS),
    "workspace --n-r": (["workspace", "--quiet", "--n-alpha", "2", "--n-beta", "2", "--n-r", "{}"], INTS),
    "check --points": (["check", "--out", "{empty}", "--points", "{}"], INTS),
    "calibrate --perturb": (
        ["calibrate", "--simulate", "3", "--noise", "0", "--out", "{fresh}", "--perturb={}"],
        NUMBERS,
    ),
    "calibrate --noise": (
        ["calibrate", "--simulate", "3", "--perturb", "0", "--out", "{fresh}", "--noise={}"],
        NUMBERS,
    ),
    "calibrate --simulate": (
        ["calibrate", "--perturb", "0", "--noise", "0", "--out", "{fresh}", "--simulate", "{}"],
        st.one_of(st.integers(max_value=20), st.integers(min_value=10**6 + 1)),
    ),
    "calibrate --target": (["calibrate", "--suggest", "21", "--target={},0,0"], NUMBERS),
}


def _option_property(tmp_path, name, value):
    template, _ = OPTIONS[name]
    text = _number_text(value)
    (tmp_path / "empty").mkdir(exist_ok=True)
    (tmp_path / "foreign.toml").write_text("# the user's own file\n")
    fresh = tmp_path / f"fresh{abs(hash((name, text)))}"
    argv = [
        str(a)
        .replace("{empty}", str(tmp_path / "empty"))
        .replace("{fresh}", str(fresh))
        .replace("{foreign}", str(tmp_path / "foreign.toml"))
        .replace("{0}", text)
        .replace("{}", text)
        for a in template
    ]
    status, _, err = run_main(argv)
    assert_well_behaved(status, err, (name, text))


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_command_options_on_extreme_values(tmp_path_factory, name):
    """Each option: a handful of examples (the default tier stays within about half a minute)."""
    tmp = tmp_path_factory.mktemp("opt")

    @settings(
        max_examples=6, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
    )
    @given(OPTIONS[name][1])
    def check(value):
        _option_property(tmp, name, value)

    check()


@pytest.mark.thorough
@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_command_options_on_extreme_values_thorough(tmp_path_factory, name):
    tmp = tmp_path_factory.mktemp("opt")

    @settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(OPTIONS[name][1])
    def check(value):
        _option_property(tmp, name, value)

    check()


@pytest.mark.parametrize(
    "argv, says",
    [
        (["dk", "--q=1e100,1e100,1e100"], "--q: leg 1: must be 1e-06 .. 1e+06 mm"),
        (["dk", "--q=1e300,1e300,1e300"], "--q: leg 1: must be 1e-06 .. 1e+06 mm"),
        (["dk", "--q=10,10,10"], "no pose has these legs"),
        (["simulate", "--gain", "1e300"], "--gain: must be 1e-06 .. 1e+06 1/s"),
        (["workspace", "--n-r", "1e300"], "invalid int value"),
    ],
)
def test_the_reported_findings_give_one_line(argv, says):
    status, out, err = run_main(argv)
    assert status == 2 and out == "" and len(err.strip().splitlines()) == 1 and says in err, err


def test_the_docs_show_the_ranges():
    from tests import docs_facts

    docs_facts.check_table(
        "ranges",
        [[ranges.USES[k].replace("|", "\\|"), r.text().replace("|", "\\|")] for k, r in ranges.RANGES.items()],
        header=["what", "range"],
    )
    from derive.commands import calibrate, check, optimize, workspace

    docs_facts.check("ranges.check_points_min", check.MIN_POINTS, ",d")
    docs_facts.check("ranges.check_points_max", check.MAX_POINTS, ",d")
    docs_facts.check("ranges.workspace_axis_max", workspace.MAX_PER_AXIS, ",d")
    docs_facts.check("ranges.workspace_poses_max", workspace.MAX_POSES, ",d")
    docs_facts.check("ranges.optimize_grid_max", optimize.MAX_GRID, ",d")
    docs_facts.check("ranges.simulated_max", calibrate.MAX_SIMULATED, ",d")
    docs_facts.check("ranges.simulate_steps_max", ranges.MAX_STEPS, ",d")


@pytest.mark.parametrize("value", [1e300, -1e7, 1e11])
def test_a_tool_path_row_out_of_range_names_row_and_column(tmp_path, value):
    from derive.conventions.errors import UsageError
    from derive.studies import toolpath

    csv = tmp_path / "path.csv"
    t = value if abs(value) > 1e10 else 0.0
    x = value if t == 0.0 else 0.0
    csv.write_text(f"t,x,y,z,ax,ay,az\n{t!r},{x!r},0,1500,0,0,1\n1e10,0,0,1500,0,0,1\n")
    with pytest.raises(UsageError) as info:
        toolpath.load(csv)
    assert "row 2" in str(info.value) and ("x:" in str(info.value) or "t:" in str(info.value)), str(info.value)
