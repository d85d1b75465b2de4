"""The shape the architecture promises: the ECU never needs the rig; the core is pure."""

from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import lcacc_ecu

PACKAGE = Path(lcacc_ecu.__file__).parent
ALGORITHM = ("params", "types", "warning", "lane", "weights", "hostmodel", "qpmaps", "mpc", "qp",
             "qp_osqp", "modes", "inverse", "envelope", "aeb", "tracks", "fusion", "controller")
#: Bus, processes, clocks and files: the shell's (the core measures no time and reads no file;
#: clocks are injected, parameter files are read by lcacc_ecu.config).
IMPURE = {"can", "cantools", "socket", "threading", "subprocess", "pathlib", "os", "lcacc_ecu.can",
          "lcacc_ecu.clock", "lcacc_ecu.node", "lcacc_ecu.config", "hil", "click", "time",
          "datetime", "tomllib", "io", "shutil", "tempfile", "glob"}
#: Calls that touch files whatever the import: ``open(...)``, ``path.read_text()``, ...
FILE_CALLS = {"open", "read_text", "write_text", "read_bytes", "write_bytes"}


def imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def fresh_python(code: str, *argv: str) -> str:
    """What ``code`` prints in a fresh interpreter (nothing imported yet), ``argv`` its
    arguments; CalledProcessError when it fails."""
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          check=True).stdout


def test_ecu_package_runs_without_the_rig():
    code = ("import sys, lcacc_ecu.node, lcacc_ecu.cli, lcacc_ecu.bench, lcacc_ecu.can.bench; "
            "bad = [m for m in sys.modules if m == 'hil' or m.startswith('hil.')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)  # its error shows in the log


def test_algorithm_modules_touch_no_bus_clock_or_files():
    for name in ALGORITHM:
        mods = imported_modules(PACKAGE / "core" / f"{name}.py")
        hits = {m for m in mods if m in IMPURE or m.split(".")[0] in {"can", "hil", "click"}}
        assert not hits, f"core/{name}.py imports {sorted(hits)}"


def _file_calls(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else None
            if name in FILE_CALLS:
                found.append(f"{name} (line {node.lineno})")
    return found


def test_algorithm_modules_open_no_files():
    for name in ALGORITHM:
        calls = _file_calls(PACKAGE / "core" / f"{name}.py")
        assert not calls, f"core/{name}.py touches files: {calls}"


def test_every_core_module_is_checked():
    modules = {p.stem for p in (PACKAGE / "core").glob("*.py")} - {"__init__"}
    assert modules == set(ALGORITHM), sorted(modules ^ set(ALGORITHM))


HIL = Path(__file__).resolve().parents[2] / "hil"
#: The rig's wings and which other wings each may import: one direction of flow,
#: trace, progress <- bus <- logs; trace <- plant <- judge <- scenario <- analysis <- third_node
#: <- rig <- sweep <- cli (the top, one module per command). trace (the run's columns) and
#: progress (how long work shows itself on stderr) are leaves.
WING_IMPORTS = {
    "trace": set(),
    "progress": set(),
    "bus": set(),
    "logs": {"bus"},
    "plant": {"trace"},
    "judge": {"trace"},
    "scenario": {"plant", "judge"},
    "analysis": {"trace", "judge", "scenario"},
    "third_node": {"trace", "plant", "judge", "scenario", "analysis"},
    "rig": {"trace", "progress", "plant", "judge", "scenario", "analysis", "bus", "logs",
            "third_node"},
    "sweep": {"trace", "progress", "plant", "judge", "scenario", "analysis", "rig"},
}
#: Files at hil/'s top: the two leaves and the entry points. Anything else belongs in a room.
HIL_TOP_FILES = {"__init__", "__main__", "entry", "trace", "progress"}
#: The most modules a room may hold before it is split by concern (hil/rig/ grew to 19).
MAX_ROOM_MODULES = 14


def _wing(path: Path) -> str:
    rel = path.relative_to(HIL)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def test_rig_wings_import_only_downstream_wings():
    for path in HIL.rglob("*.py"):
        wing = _wing(path)
        if wing not in WING_IMPORTS:
            continue  # cli, __main__: the top
        used = {m.split(".")[1] for m in imported_modules(path)
                if m.startswith("hil.") and len(m.split(".")) > 1}
        bad = used - WING_IMPORTS[wing] - {wing}
        assert not bad, f"{path.relative_to(HIL)} ({wing}) imports {sorted(bad)}"


def test_hil_is_rooms_each_with_one_concern() -> None:
    """Every package under hil/ is a wing the flow above knows, says what it holds, and stays
    small enough to read; hil/'s top holds only the leaves and the entry points."""
    top = {p.stem for p in HIL.glob("*.py")}
    assert top == HIL_TOP_FILES, sorted(top ^ HIL_TOP_FILES)
    rooms = {p.parent.name for p in HIL.glob("*/__init__.py")}
    assert rooms == set(WING_IMPORTS) - HIL_TOP_FILES | {"cli"}, rooms
    for room in rooms:
        init = HIL / room / "__init__.py"
        assert ast.get_docstring(ast.parse(init.read_text())), f"hil/{room}/ says nothing"
        modules = [p for p in (HIL / room).glob("*.py") if p.stem != "__init__"]
        if room != "cli":  # the command line: one module per command, however many
            assert len(modules) <= MAX_ROOM_MODULES, (room, len(modules))


def test_every_lcacc_command_lives_in_its_own_module() -> None:
    """cantools' layout: `lcacc NAME` is hil/cli/NAME.py (the ECU's own commands come from
    lcacc_ecu.cli), so a command is found by its name and never grows a shared module."""
    from hil.cli import main
    from lcacc_ecu.cli import ECU_COMMANDS

    ecu_commands = {c.name for c in ECU_COMMANDS}
    for name, command in main.commands.items():
        module = command.callback.__module__ if command.callback else ""
        if name in ecu_commands:
            assert module.startswith("lcacc_ecu."), (name, module)
        else:
            assert module == f"hil.cli.{name}", (name, module)
    files = {p.stem for p in (HIL / "cli").glob("*.py")} - {"__init__", "common"}
    assert files == set(main.commands) - ecu_commands, files


#: The one place in hil/ that turns "the run's profile and params file" into Params (through
#: lcacc_ecu.config.load_profile; no Params() of its own). Everything else gets them handed in.
PARAMS_DEFAULTS_AT = {"rig/run_params.py"}


def _default_params_calls(path: Path) -> list[int]:
    """Lines of ``Params()`` calls (no arguments) in ``path``."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and not node.args and not node.keywords:
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) \
                else None
            if name == "Params":
                lines.append(node.lineno)
    return lines


def test_hil_builds_default_params_in_one_place_only():
    found = {}
    for path in HIL.rglob("*.py"):
        rel = path.relative_to(HIL).as_posix()
        if rel in PARAMS_DEFAULTS_AT:
            continue
        if lines := _default_params_calls(path):
            found[rel] = lines
    assert not found, f"Params() outside {sorted(PARAMS_DEFAULTS_AT)}: {found}"
    for rel in PARAMS_DEFAULTS_AT:
        assert "load_profile(" in (HIL / rel).read_text(), f"{rel} no longer loads the profile"


def test_the_command_line_loads_no_bus_dbc_or_solver_stack_until_a_command_runs():
    """Issue 26: `lcacc --help` took ~2 s because importing the CLI imported python-can (and
    with it asammdf and pandas when installed), cantools and the UDS client. Each command now
    imports what it uses; the import of the CLI itself loads none of them."""
    heavy = ("can", "cantools", "numpy", "udsoncan", "isotp", "osqp", "skfuzzy", "scipy")
    code = ("import sys, hil.cli, lcacc_ecu.cli; "
            f"print(','.join(m for m in {heavy!r} if m in sys.modules))")
    out = fresh_python(code).strip()
    assert out == "", f"importing the CLI loaded {out}"


def test_a_node_process_imports_python_can_without_its_mf4_stack_unless_asked():
    """Issue 26: python-can imports asammdf (and with it pandas, canmatrix) at `import can`
    when installed: ~1 s of every node's start-up. The process entry points hide it unless
    the command line names an .mf4 file."""
    code = ("import sys; from lcacc_ecu.can.lean_import import skip_mf4_support; "
            "hidden = skip_mf4_support(sys.argv[1:]); import can; "
            "print(hidden, sys.modules.get('asammdf') is not None, 'canmatrix' in sys.modules)")

    def run(*argv: str) -> list[str]:
        return fresh_python(code, *argv).split()

    assert run("run", "s1") == ["True", "False", "False"]
    if importlib.util.find_spec("asammdf") is not None:  # the [mf4] / [dev] extras
        assert run("run", "s1", "--log", "OUT.MF4") == ["False", "True", "True"]


def test_a_sweep_worker_runs_its_variants_without_python_cans_mf4_stack():
    """A Dask worker process imports the rig when its first variant arrives: without the
    MF4 stack (asammdf, pandas; ~0.9 s once per worker), as the CLI's processes do."""
    code = ("import sys; from hil.sweep.worker import run_variant; "
            "row = run_variant({'key': 'k', 'variant': 'v', 'controller': 'lcacc', "
            "'toml': 'duration_s = [', 'values': {}}); "
            "print('can' in sys.modules, sys.modules.get('asammdf') is not None, "
            "bool(row['error']))")
    out = fresh_python(code).split()
    assert out == ["True", "False", "True"]  # the rig loaded, asammdf not; the bad file's row


def test_km_h_is_converted_in_one_place() -> None:
    """Issue 27: the km/h factor was a literal 3.6 in 18 places; lcacc_ecu.units owns it."""
    root = PACKAGE.parent
    factor = re.compile(r"[*/]\s*3\.6(?![\d.])|(?<![\d.])3\.6\s*[*/]|,\s*3\.6\s*[,)]")
    hits = [f"{path.relative_to(root)}:{n}"
            for folder in ("lcacc_ecu", "hil", "tools")
            for path in sorted((root / folder).rglob("*.py")) if path.name != "units.py"
            for n, line in enumerate(path.read_text().splitlines(), 1)
            if factor.search(line.split("#")[0])]
    assert not hits, f"use lcacc_ecu.units instead of 3.6: {hits}"


def _row_names(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> set[str]:
    """The parameters of ``fn`` typed as trace rows (``Row``, ``Sequence[Row]``...), and the
    loop variables that run over them."""
    names = {a.arg for a in (*fn.args.args, *fn.args.kwonlyargs)
             if a.annotation is not None and "Row" in ast.unparse(a.annotation)}
    for node in ast.walk(fn):
        if isinstance(node, (ast.For, ast.comprehension)) and isinstance(node.iter, ast.Name) \
                and node.iter.id in names and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def trace_keys_used(source: str) -> list[tuple[str, int]]:
    """Every string literal used as a column of a trace row in ``source``: ``row["x"]``,
    ``row.get("x")`` and ``helper(row, "x")`` (the judge's ``_f``/``_col``), on names typed
    ``Row``; with its line."""
    found = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        rows = _row_names(fn)
        for node in ast.walk(fn) if rows else ():
            key = None
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) \
                    and node.value.id in rows:
                key = node.slice
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr == "get" and isinstance(node.func.value, ast.Name) \
                    and node.func.value.id in rows and node.args:
                key = node.args[0]
            elif isinstance(node, ast.Call) and len(node.args) >= 2 \
                    and isinstance(node.args[0], ast.Name) and node.args[0].id in rows:
                key = node.args[1]
            if isinstance(key, ast.Constant) and isinstance(key.value, str):
                found.append((key.value, node.lineno))
    return found


def test_every_trace_column_the_judge_and_the_analysis_name_is_in_the_vocabulary() -> None:
    """Issue 27: a typo in a column name read as a missing column (0.0 through ``.get``);
    every literal column on a ``Row`` anywhere in hil and tools is one of hil.trace's."""
    from hil.trace import TRACE_COLUMNS

    sample = ("def f(rows: Sequence[Row]) -> float:\n"
              "    return sum(_f(r, 'v_hots_mps') + r['t_s'] for r in rows)\n")
    assert trace_keys_used(sample) == [("v_hots_mps", 2), ("t_s", 2)]  # the scan can fail
    root = PACKAGE.parent
    used = [(f"{path.relative_to(root)}:{line}", key)
            for folder in ("hil", "tools") for path in sorted((root / folder).rglob("*.py"))
            for key, line in trace_keys_used(path.read_text())]
    assert len(used) > 100  # the judge and the analysis are covered, not skipped
    unknown = [(where, key) for where, key in used if key not in TRACE_COLUMNS]
    assert not unknown, f"not a trace column (hil.trace.TRACE_COLUMNS): {unknown}"


def test_toml_is_decoded_and_checked_in_one_place() -> None:
    """Issue 27: three home-made TOML validation engines became one (lcacc_ecu/tomlfile.py):
    scenarios, sweep specs and parameter files decode through it, so a bad file of any kind
    is reported the same way (file, dotted field, problem)."""
    root = Path(__file__).resolve().parents[2]
    owner = root / "lcacc_ecu" / "tomlfile.py"
    decoders = [p.relative_to(root).as_posix()
                for pkg in ("lcacc_ecu", "hil") for p in (root / pkg).rglob("*.py")
                if p != owner and "tomllib" in imported_modules(p)]
    assert not decoders, f"decodes TOML itself (use lcacc_ecu.tomlfile.read_toml): {decoders}"
    for reader in ("hil/scenario/schema.py", "hil/sweep/spec.py", "lcacc_ecu/config.py"):
        assert "lcacc_ecu.tomlfile" in imported_modules(root / reader), reader



def test_the_world_does_not_take_the_ecus_calibration() -> None:
    """Issue 27: the plant loaded the ECU's whole Params for one value (the driver's
    lane-change completion offset). The world now takes that value; hil/plant may reuse the
    declaration machinery (p, _Section) but never the ECU's Params."""
    for path in (HIL / "plant").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "lcacc_ecu.core.params":
                names = {a.name for a in node.names}
                assert "Params" not in names, f"{path.relative_to(HIL)} takes the ECU's Params"


def _imports_limits(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (
                node.module == "lcacc_ecu.can.limits"
                or (node.module == "lcacc_ecu.can" and any(a.name == "limits"
                                                           for a in node.names))):
            return True
    return False


def test_bus_ranges_have_one_owner_the_dbc() -> None:
    """Issue 27: the time gap's range was 0.5-5 / 0.8-2.2 / 0.8-3.0 / (0, 5] in four places.
    Whatever checks a value that travels on the bus takes its range from lcacc_ecu.can.limits
    (read from the DBC): the scenario schema, the injector and the parameter files; and the
    ranges `lcacc inject --help` quotes are those of their owners (the DBC's for what the
    driver sends, the parameter set's for what the ECU clamps to)."""
    from hil.cli.inject import INJECT_HELP
    from lcacc_ecu.can import limits
    from lcacc_ecu.core.params import Params
    from lcacc_ecu.units import KMH_PER_MPS

    root = Path(__file__).resolve().parents[2]
    for rel in ("hil/scenario/schema.py", "hil/third_node/injector.py", "lcacc_ecu/config.py"):
        assert _imports_limits(root / rel), f"{rel} checks bus values without can.limits"
    p = Params()
    owners = {
        r"set-speed KMH \(([\d.]+)\.\.([\d.]+)\)": (limits.set_speed().minimum * KMH_PER_MPS,
                                                   limits.set_speed().maximum * KMH_PER_MPS),
        r"time-gap S \(([\d.]+)\.\.([\d.]+)\)": (limits.time_gap().minimum,
                                                limits.time_gap().maximum),
        r"style C \(([\d.]+)\.\.([\d.]+)\)": (limits.style().minimum, limits.style().maximum),
        r"time gap to ([\d.]+)\.\.([\d.]+) s": (p.following.tau_min_s, p.following.tau_max_s),
        r"style to ([\d.]+)\.\.([\d.]+),": (p.mss.style_min, p.mss.style_max),
    }
    text = " ".join(INJECT_HELP.split())
    for pattern, (low, high) in owners.items():
        found = re.search(pattern, text)
        assert found, f"lcacc inject --help no longer quotes {pattern!r}"
        quoted = (float(found.group(1)), float(found.group(2)))
        assert abs(quoted[0] - low) < 0.05 and abs(quoted[1] - high) < 0.05, (pattern, quoted,
                                                                              (low, high))


def test_an_ecu_with_the_shipped_calibration_starts_without_scipy_or_solver_stacks():
    """Issue 26: scipy.linalg (~0.2-0.4 s of every ECU start-up) was imported for one matrix
    exponential of the lag model, now in closed form; scikit-fuzzy and OSQP only when a
    calibration or a run asks for them."""
    code = ("import sys, lcacc_ecu.node; from lcacc_ecu.fuzzy_map import load_map; "
            "from lcacc_ecu.core.controller import Controller; "
            "from lcacc_ecu.core.params import Params; assert load_map(); "
            "Controller(Params()).prepare_for_real_time(); "
            "print(','.join(m for m in ('scipy', 'skfuzzy', 'osqp') if m in sys.modules))")
    out = fresh_python(code).strip()
    assert out == "", f"the ECU's controller loaded {out}"


def test_an_in_process_run_loads_neither_the_embedded_bus_nor_the_uds_client(
        tmp_path: Path) -> None:
    """Issue 26: the launcher imported the embedded bus for every run, and with it
    python-can-remote, whose import makes a default SSL context (~45 ms of `lcacc run
    --inproc`'s start), and the UDS client (udsoncan, ~30 ms) that identifies an external
    ECU. An in-process run has no bus to embed and no external ECU: each is imported where
    a run uses it."""
    code = ("import sys\nfrom hil.cli import entry\n"  # the `lcacc` program's own path
            "sys.argv = ['lcacc', 'run', 'cruise', '--inproc', '-q', '--no-report', '--out', "
            "sys.argv[1]]\ntry:\n    entry()\n"
            "except SystemExit as done:\n    assert done.code == 0, done.code\n"
            "print('hil.rig.launcher' in sys.modules, 'can_remote' in sys.modules, "
            "'udsoncan' in sys.modules)")
    out = fresh_python(code, str(tmp_path / "out")).split()
    assert out[-3:] == ["True", "False", "False"]
    assert (tmp_path / "out" / "summary.json").is_file()
