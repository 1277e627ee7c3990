"""A fuzzer of the error contract: a command, a field path drawn from the typed dataclasses and a hostile value.

Contract asserted on every example: exit 0 or 2; on 2 exactly one stderr line, starting ``idse COMMAND:``, that
names the field (its dotted path, its name, or its section for a cross-field rule); no traceback; bounded time;
nothing written on error and nothing outside ``--out`` touched. The bulk runs ``idse.cli.main`` in-process with
``--check`` (validate and estimate the work, run nothing), so hundreds of examples take seconds; a few examples
run real subprocesses, and a few run real short simulations so the engine path is fuzzed too.

Profiles: the default suite runs ``FAST`` examples per test; ``pytest -m slow`` runs ``SLOW``.
"""

import dataclasses
import json
import math
import time
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diagrams.scenario import Scenario
from models.parameters import ArmParameters
from planning.spec import PlanScenario
from tests.cli_inprocess import call_idse
from tests.conftest import REPO, run_idse
from tuning.criteria import TuningSpec

FAST, SLOW = 60, 1500
CASE = str(REPO / "scenarios" / "case_study.yaml")
SECONDS_PER_CHECK = 10.0
"""Bound on one --check example (validation and work estimates only)."""


def leaf_paths(schema, prefix: str = "") -> list[tuple[str, object]]:
    """(dotted path, type) of every field of a dataclass schema, nested dataclasses expanded; lists of
    dataclasses get their first item expanded as ``name[0].field``."""
    out = []
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        t, path = hints[f.name], f"{prefix}{f.name}"
        if dataclasses.is_dataclass(t):
            out += leaf_paths(t, path + ".")
            continue
        args = typing.get_args(t)
        if typing.get_origin(t) is list and args and dataclasses.is_dataclass(args[0]):
            out.append((path, t))
            out += leaf_paths(args[0], path + "[0].")
            continue
        out.append((path, t))
    return out


SCENARIO_PATHS = [p for p, _ in leaf_paths(Scenario) if "[0]" not in p]
PLAN_PATHS = [p for p, _ in leaf_paths(PlanScenario) if "[0]" not in p]
TUNING_PATHS = [p for p, _ in leaf_paths(TuningSpec) if "[0]" not in p]
PARAM_PATHS = [p for p, _ in leaf_paths(ArmParameters)]

HOSTILE = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, -1.0, 0.0, 0, -1, 10**30, -(10**30), 2**63,
           True, False, None, "", "abc", "x" * 5000, "\u00e9\u4e2d", [], [math.nan], [1e300, -1e300], {}, {"a": 1},
           [[]], "1e-3", "-0", 1e-9, 1e9, "\U00010000"]  # the last is written as YAML surrogate escapes
values = st.one_of(
    st.sampled_from(HOSTILE),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**25), max_value=10**25),
    st.text(max_size=30),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
)


def yaml_value(v) -> str:
    """A value as YAML flow text (json.dumps is valid YAML for strings, with every control character escaped)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(yaml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k))}: {yaml_value(x)}" for k, x in v.items()) + "}"


def nested_yaml(path: str, value) -> str:
    """YAML text setting one dotted path (``a.b[0].c``) to ``value``; a list item comes with 5 default siblings."""
    keys = path.split(".")
    text = yaml_value(value)
    for key in reversed(keys):
        if key.endswith("[0]"):
            text = f"{{{key[:-3]}: [{text}, {{}}, {{}}, {{}}, {{}}, {{}}]}}"
        else:
            text = f"{{{key}: {text}}}"
    return text + "\n"


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
            for p in sorted(folder.rglob("*"))}


def check_contract(result, path: str, before: dict, after: dict, out: str | None, elapsed: float,
                   allowed=(0, 2), limit_s: float = SECONDS_PER_CHECK, value: str | None = None) -> None:
    assert result.returncode in allowed, (path, result.returncode, result.stderr[-1500:])
    assert "Traceback" not in result.stderr, result.stderr[-1500:]
    assert elapsed < limit_s, (path, elapsed)
    if result.returncode == 0:
        # Only --out may change.
        changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
        assert all(out and (k == out or k.startswith(out + "/")) for k in changed), (path, changed)
        return
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, (path, result.stderr[-1500:])
    line = lines[0]
    assert line.startswith("idse ") and ": error: " in line, line
    leaf = path.split(".")[-1].replace("[0]", "")
    section = path.split(".")[0].replace("[0]", "")
    names_it = (path in line or leaf in line or f"{section}." in line or f"{section}:" in line
                or f"{section}[" in line or "--set" in line
                or (value is not None and value.strip() and (value[:40] in line or repr(value)[1:41] in line)))
    assert names_it, (path, line)
    assert "float64" not in line and len(line) < 2000, line
    assert before == after, (path, "written on error")  # nothing written on error


def run_checked(tmp: Path, argv: list[str], path: str, out: str | None = None, allowed=(0, 2),
                value: str | None = None):
    before = snapshot(tmp)
    start = time.perf_counter()
    result = call_idse(*argv, cwd=tmp)
    elapsed = time.perf_counter() - start
    check_contract(result, path, before, snapshot(tmp), out, elapsed, allowed, value=value)
    return result


def fuzz_settings(n: int):
    return settings(max_examples=n, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def one_example(tmp_path_factory, command: str, path: str, value) -> None:
    tmp = tmp_path_factory.mktemp("fuzz")
    if command in ("simulate", "case-study"):
        prefix = ["simulate", CASE] if command == "simulate" else ["case-study"]
        run_checked(tmp, [*prefix, "--out", "out", "--check", "--set", f"{path}={yaml_value(value)}"], path)
    elif command == "plan":
        (tmp / "plan.yaml").write_text(nested_yaml(path, value))
        run_checked(tmp, ["plan", "plan.yaml", "--out", "out", "--check"], path)
        (tmp / "plan.yaml").unlink()
    elif command == "tune":
        (tmp / "t.yaml").write_text(nested_yaml(path, value))
        run_checked(tmp, ["tune", "t.yaml", "--out", "out", "--check"], path)
    else:  # design, model export: parameter files
        (tmp / "p.yaml").write_text(nested_yaml(path, value))
        argv = ["design", "--params", "p.yaml"] if command == "design" else \
            ["model", "export", "--params", "p.yaml", "--out", "m.sdf"]
        run_checked(tmp, argv, path, out="m.sdf")


examples = st.one_of(
    st.tuples(st.sampled_from(["simulate", "case-study"]), st.sampled_from(SCENARIO_PATHS), values),
    st.tuples(st.just("plan"), st.sampled_from(PLAN_PATHS), values),
    st.tuples(st.just("tune"), st.sampled_from(TUNING_PATHS), values),
    st.tuples(st.sampled_from(["design", "model"]), st.sampled_from(PARAM_PATHS), values),
)


@fuzz_settings(FAST)
@given(example=examples)
def test_fuzz_a_field_with_a_hostile_value_keeps_the_contract(tmp_path_factory, example):
    one_example(tmp_path_factory, *example)


@pytest.mark.slow
@fuzz_settings(SLOW)
@given(example=examples)
def test_fuzz_a_field_with_a_hostile_value_keeps_the_contract_long(tmp_path_factory, example):
    one_example(tmp_path_factory, *example)


FILE_COMMANDS = {
    "simulate": lambda f: ["simulate", f, "--out", "out", "--check"],
    "plan": lambda f: ["plan", f, "--out", "out", "--check"],
    "tune": lambda f: ["tune", f, "--check"],
    "design": lambda f: ["design", "--params", f],
}
file_bytes = st.one_of(
    st.binary(max_size=200),
    st.sampled_from([b"\xff\xfe", b"\xef\xbb\xbf" + b"name: bom\n", b"\x00" * 10, b"a: 1\na: 2\n", b"- [\n", b"[1, 2]",
                     b"{", b"\x80abc", "duration_s: 1\n".encode("utf-16")]),
    st.text(max_size=100).map(lambda s: s.encode("utf-8", "surrogatepass")),
)


@fuzz_settings(FAST)
@given(command=st.sampled_from(sorted(FILE_COMMANDS)), data=file_bytes)
def test_fuzz_any_bytes_as_an_input_file_keep_the_contract(tmp_path_factory, command, data):
    tmp = tmp_path_factory.mktemp("bytes")
    (tmp / "in.yaml").write_bytes(data)
    run_checked(tmp, FILE_COMMANDS[command]("in.yaml"), "in.yaml")


OPTION_ARGV = {
    "--out": lambda v: ["simulate", CASE, "--check", "--out", v],
    "--realtime": lambda v: ["simulate", CASE, "--check", "--out", "out", "--realtime", v],
    "--config": lambda v: ["design", "--config", v],
    "--target-radius": lambda v: ["design", "--target-radius", v],
    "--ballast-position": lambda v: ["design", "--ballast-position", v],
    "--joint": lambda v: ["tune", "--check", "--joint", v],
    "--set": lambda v: ["case-study", "--check", "--out", "out", "--set", v],
    "--params": lambda v: ["model", "export", "--out", "m.sdf", "--params", v],
}
option_values = st.one_of(st.sampled_from(["", " ", "nan", "-inf", "1e999", "-1", "0", "..", "/", "a\x00b", "=",
                                           "x" * 5000, "--", "-h0", "\udcff", "out/../..", "a=b=c", ".=1"]),
                          st.text(max_size=40))


@fuzz_settings(FAST)
@given(option=st.sampled_from(sorted(OPTION_ARGV)), value=option_values)
def test_fuzz_command_line_option_values_keep_the_contract(tmp_path_factory, option, value):
    tmp = tmp_path_factory.mktemp("opt")
    out = "m.sdf" if option == "--params" else "out"
    run_checked(tmp, OPTION_ARGV[option](value), option.lstrip("-"), out=out, value=value)  # or the value named


@pytest.mark.slow
@fuzz_settings(SLOW)
@given(option=st.sampled_from(sorted(OPTION_ARGV)), value=option_values)
def test_fuzz_command_line_option_values_keep_the_contract_long(tmp_path_factory, option, value):
    test_fuzz_command_line_option_values_keep_the_contract.hypothesis.inner_test(tmp_path_factory, option, value)


ENGINE_PATHS = [p for p in SCENARIO_PATHS if p.split(".")[0] in ("instrumentation", "controller", "model_errors",
                                                                   "disturbances", "plant_time_step_s", "seed")
                and "plugin" not in p]


@fuzz_settings(8)
@given(path=st.sampled_from(ENGINE_PATHS), value=st.sampled_from(HOSTILE + [1e3, 1e6, 1e-6, 0.5, 2]))
def test_fuzz_real_short_runs_keep_the_contract(tmp_path_factory, path, value):
    """The engine path: hostile values that pass validation really run (0.05 s); exit 0, 1 (diverged) or 2."""
    tmp = tmp_path_factory.mktemp("run")
    argv = ["case-study", "--out", "out", "--quiet", "--set", "duration_s=0.05", "--set", "outputs.plots=false",
            "--set", "outputs.replay=false", "--set", "outputs.diagram_svg=false",
            "--set", f"{path}={yaml_value(value)}"]
    before = snapshot(tmp)
    start = time.perf_counter()
    result = call_idse(*argv, cwd=tmp)
    elapsed = time.perf_counter() - start
    assert elapsed < 120.0
    if result.returncode == 1:  # diverged: one line, nothing written
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and ("failed" in lines[0] or "non-finite" in lines[0]), result.stderr[-1500:]
        assert before == snapshot(tmp)
        return
    check_contract(result, path, before, snapshot(tmp), "out", 0.0)


@fuzz_settings(3)
@given(example=examples)
def test_fuzz_through_real_subprocesses(tmp_path_factory, example):
    """A few examples through the console command itself: the same contract with a real process."""
    command, path, value = example
    tmp = tmp_path_factory.mktemp("proc")
    prefix = ["simulate", CASE] if command == "simulate" else ["case-study"]
    if command not in ("simulate", "case-study"):
        prefix, path = ["case-study"], "settle_s"
    before = snapshot(tmp)
    start = time.perf_counter()
    proc = run_idse(*prefix, "--out", "out", "--check", "--set", f"{path}={yaml_value(value)}", cwd=tmp, timeout=60)
    # A subprocess pays the interpreter and pydrake start-up on top of the check itself.
    check_contract(proc, path, before, snapshot(tmp), None, time.perf_counter() - start, limit_s=60.0)


@pytest.mark.slow
@pytest.mark.parametrize("command, paths", [("simulate", SCENARIO_PATHS), ("plan", PLAN_PATHS),
                                            ("tune", TUNING_PATHS), ("design", PARAM_PATHS)],
                         ids=["simulate", "plan", "tune", "design"])
def test_every_field_with_every_listed_hostile_value_keeps_the_contract(tmp_path_factory, command, paths):
    """The exhaustive grid behind the sampled tests: each field path x each value of HOSTILE (about 6800 runs)."""
    for path in paths:
        for value in HOSTILE:
            one_example(tmp_path_factory, command, path, value)
