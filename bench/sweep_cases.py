"""The sweep's one-command cases (:mod:`bench.sweep`): the command line, spec values, data dirs, ids,
``--configs`` files, overwrites and security. Each case is a dict: ``cat``, ``name``, ``argv`` (with
``{data}``, ``{work}``, ``{plan}``, ... filled in per case), ``expect`` (``refuse``, ``ok``,
``either``), optional ``codes``, ``data`` (``copy``: a private copy of the build; ``none``),
``setup`` (what :func:`prepare` makes first) and ``check`` (what :func:`after` looks at)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pandas as pd

from pipeline.spec import load_spec
from pipeline.spec_tables import PLAN_TABLES
from rplan.physics.params import PhysicsParams
from rplan.store.catalog import Catalog

HOSTILE = "<img src=x onerror=alert(1)>"
COMMANDS = [["build"], ["transitions", "summary"], ["transitions", "list"], ["spec"], ["plan", "list"],
            ["plan", "show"], ["plan", "explain"], ["plan", "predict"], ["plan", "export"], ["validate"], ["grow"],
            ["dashboard"], ["verify"], ["serve"]]
#: What each command needs beyond a data dir to get past its parser (plan commands: the default plan).
REQUIRED = {"plan show": ["{plan}"], "plan explain": ["{plan}", "--state", "20,0,40,0,20,0"],
            "plan predict": ["{plan}", "--states", "{work}/states.csv", "--out", "{work}/p.parquet"],
            "plan export": ["{plan}", "--format", "btcpp", "--out", "{work}/bt"],
            "build": ["--spec", "tiny"], "spec": ["--spec", "tiny"], "validate": ["--preset", "tiny", "--suite",
                                                                                  "lattice"],
            "grow": ["--spec", "tiny", "--episodes", "4"], "transitions summary": ["{dataset}"],
            "dashboard": ["--preset", "tiny"]}
STATES_CSV = "d_rb,a_rb,d_rg,a_rg,d_bg,a_bg\n20,0,40,0,20,0\n20,45,20,0,20,-45\n"
CONFIG_HEADER = "robot_x,robot_y,heading_deg,box_x,box_y,goal_x,goal_y"


def ids_of(base: Path) -> dict:
    """The build's artefacts by role (ids and paths relative to the data dir)."""
    cat = Catalog(base)
    s = cat.latest_set("tiny")
    (run,) = cat.runs()
    plans = sorted(e.id for e in cat.plans())
    return {"plan": s.default, "other_plan": next(p for p in plans if p != s.default), "plans": plans,
            "dataset": cat.datasets()[0].id, "run": str(run.path.relative_to(base)),
            "set": str(next(cat.sets_root.glob("*.json")).relative_to(base))}


def case(cat, name, argv, expect="refuse", data="copy", **kw) -> dict:
    return {"module": "cases", "cat": cat, "name": name, "argv": list(argv), "expect": expect, "data": data, **kw}


def with_data(cmd: list[str], data="{data}") -> list[str]:
    return [*cmd, *REQUIRED.get(" ".join(cmd), []), "--data-dir", data]


# --- the command line ---------------------------------------------------------------------------
def command_line() -> list[dict]:
    out = [case("command line", "no command", [], data="none"),
           case("command line", "unknown command", ["frobnicate"], data="none"),
           case("command line", "--help", ["--help"], "ok", data="none"),
           case("command line", "transitions without subcommand", ["transitions"], data="none"),
           case("command line", "plan without subcommand", ["plan"], data="none"),
           case("command line", "plan unknown subcommand", ["plan", "apply"], data="none"),
           case("command line", "-v alone", ["-v"], data="none")]
    for cmd in COMMANDS:
        n = " ".join(cmd)
        out += [case("command line", f"{n} --help", [*cmd, "--help"], "ok", data="none"),
                case("command line", f"{n} unknown option", [*with_data(cmd), "--bogus"]),
                case("command line", f"{n} unknown option=value", [*with_data(cmd), "--bogus=1"]),
                case("command line", f"{n} extra positional", [*with_data(cmd), "extra", "extra2"]),
                case("command line", f"{n} --data-dir without value", [*cmd, *REQUIRED.get(n, []), "--data-dir"]),
                case("command line", f"{n} single-dash unknown", [*with_data(cmd), "-x"]),
                case("command line", f"{n} -v after", [*cmd, "--help", "-v"], "ok", data="none")]
        if n in ("plan show", "plan explain", "plan predict", "plan export", "transitions summary"):
            first_opt = 2 if n != "transitions summary" else 2
            out.append(case("command line", f"{n} without its positional", [*cmd, *REQUIRED[n][1:first_opt - 1],
                                                                             "--data-dir", "{data}"]
                            if n == "transitions summary" else [*cmd, "--data-dir", "{data}"], "either"
                            if n == "transitions summary" else "refuse"))
    for flag, cmds in {"--runner": (["build"], ["validate"]), "--engine": (["build"], ["validate"], ["grow"]),
                       "--format": (["plan", "export"],), "--suite": (["validate"],)}.items():
        for cmd in cmds:
            for bad in ("nope", "", "THREADS"):
                argv = [*with_data(cmd), flag, bad]
                if flag == "--format":  # replace the required one
                    argv = [*cmd, "{plan}", "--format", bad, "--out", "{work}/bt", "--data-dir", "{data}"]
                out.append(case("command line", f"{' '.join(cmd)} {flag} {bad!r}", argv))
    out += [case("command line", "validate --suite and --configs", [*with_data(["validate"]), "--configs", "x.csv"]),
            case("command line", "grow --episodes abc", ["grow", "--spec", "tiny", "--episodes", "abc",
                                                         "--data-dir", "{data}"]),
            case("command line", "grow --episodes -5", ["grow", "--spec", "tiny", "--episodes", "-5",
                                                        "--data-dir", "{data}"]),
            case("command line", "grow --episodes 0", ["grow", "--spec", "tiny", "--episodes", "0",
                                                       "--data-dir", "{data}"]),
            case("command line", "grow --episodes 10**12", ["grow", "--spec", "tiny", "--episodes", "1000000000000",
                                                            "--data-dir", "{data}"]),
            case("command line", "grow --rule nope", ["grow", "--spec", "tiny", "--rule", "nope", "--data-dir",
                                                      "{data}"]),
            case("command line", "grow --rule ''", ["grow", "--spec", "tiny", "--rule", "", "--data-dir", "{data}"]),
            case("command line", "build --dask-address garbage", ["build", "--spec", "tiny", "--run-flow",
                                                                  "--dask-address", "garbage", "--engine", "local",
                                                                  "--data-dir", "{data}"]),
            case("command line", "serve without a server", ["serve", "--data-dir", "{data}"]),
            case("command line", "serve --no-schedules without a server", ["serve", "--no-schedules",
                                                                            "--data-dir", "{data}"])]
    for state in ("1,2,3,4,5", "1,2,3,4,5,6,7", "a,b,c,d,e,f", "nan,0,0,0,0,0", "inf,0,0,0,0,0", "", "1e309,0,0,0,0,0",
                  "-20,0,40,0,20,0", "20;0;40;0;20;0"):
        out.append(case("command line", f"plan explain --state {state!r}",
                        ["plan", "explain", "{plan}", "--state", state, "--data-dir", "{data}"]))
    out.append(case("command line", "plan explain an angle past 360 (wraps)", ["plan", "explain", "{plan}",
                                                                             "--state", "20,9999,40,0,20,0",
                                                                             "--data-dir", "{data}"], "either"))
    out.append(case("command line", "plan explain a good state", ["plan", "explain", "{plan}", "--state",
                                                                   "20,0,40,0,20,0", "--data-dir", "{data}"], "ok"))
    out.append(case("command line", "spec --spec an empty TOML file (every default)", ["spec", "--spec",
                                                                                    "{work}/empty.toml"], "either",
                    data="none", setup="bad_specs"))
    for spec in ("nope", "nope.toml", "/etc/passwd", "{work}", "", "{work}/bad.toml"):
        for cmd in (["build"], ["spec"], ["grow"]):
            out.append(case("command line", f"{cmd[0]} --spec {spec!r}",
                            [cmd[0], "--spec", spec, *(["--data-dir", "{data}"] if cmd[0] != "spec" else [])],
                            setup="bad_specs"))
    for preset in ("nope", "", "../tiny"):
        out += [case("command line", f"validate --preset {preset!r}", ["validate", "--preset", preset, "--suite",
                                                                       "lattice", "--data-dir", "{data}"]),
                case("command line", f"plan show latest --preset {preset!r}", ["plan", "show", "latest", "--preset",
                                                                               preset, "--data-dir", "{data}"]),
                case("command line", f"dashboard --preset {preset!r}", ["dashboard", "--preset", preset,
                                                                        "--data-dir", "{data}"], "either")]
    for variant in ("nope", "", "RADIUS"):
        out.append(case("command line", f"plan show latest --variant {variant!r}",
                        ["plan", "show", "latest", "--preset", "tiny", "--variant", variant, "--data-dir", "{data}"]))
    out.append(case("command line", "--spec names a directory beside a preset's name", ["build", "--spec", "tiny",
                                                                                       "--data-dir", "{data}"],
                    "either", setup="shadow_dir", cwd="shadow"))
    return out


# --- spec values ----------------------------------------------------------------------------------
def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict) and v:
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def spec_keys() -> dict[str, str]:
    """Every key of the tiny spec (its tables' fields too) and its type: int, float, bool, str, list, table."""
    keys = {}
    for k, v in _leaves(load_spec("tiny").model_dump(mode="python")):
        keys[k] = ("table" if isinstance(v, dict) else "bool" if isinstance(v, bool) else
                   "int" if isinstance(v, int) else "float" if isinstance(v, float) else
                   "list" if isinstance(v, list | tuple) else "str")
    for k, v in PhysicsParams().to_dict().items():
        keys[f"validation.physics.{k}"] = ("bool" if isinstance(v, bool) else "int" if isinstance(v, int) else
                                           "float" if isinstance(v, float) else "str")
    for t, cls in PLAN_TABLES.items():
        for f in dataclasses.fields(cls):
            ty = str(f.type)
            keys[f"plan.{t}.{f.name}"] = ("bool" if "bool" in ty else "int" if ty.startswith("int") else
                                          "float" if "float" in ty else "str")
    keys.pop("name", None)
    return keys


#: Values of the wrong type, and out of every key's range (negative and huge), per type.
BAD_VALUES = {"int": ["-1e300", "abc"], "float": ["-1e300", "abc"], "bool": ["2", "abc"], "str": ["[1]"],
              "list": ['["nope"]'], "table": ["5"]}
#: Free strings (any text is a value): only a wrong type is wrong.
FREE_STRINGS = {"description", "configurations.file", "runner.address"}


def spec_values(quick: bool) -> list[dict]:
    out = []
    for i, (key, ty) in enumerate(sorted(spec_keys().items())):
        values = BAD_VALUES[ty][:1] if quick or i % 3 else BAD_VALUES[ty]  # a wrong type for every third key
        if key in FREE_STRINGS:
            values = ["[1]"]
        for v in values:
            out.append(case("spec values", f"{key}={v}", ["spec", "--spec", "tiny", "--set", f"{key}={v}"],
                            data="none"))
    tables = sorted({k.rsplit(".", 1)[0] for k in spec_keys() if "." in k} | {"plan.backtrack", "validation.physics"})
    for t in ["", *tables]:
        key = f"{t}.nope" if t else "nope"
        out.append(case("spec values", f"unknown key {key}", ["spec", "--spec", "tiny", "--set", f"{key}=1"],
                        data="none"))
    for text in ("world.margin", "=1", "world..margin=1", "world.margin.x=1", ".world=1", "world.margin==1",
                 "world.margin=1 2", "world.margin=[", "world=5"):
        out.append(case("spec values", f"malformed --set {text!r}", ["spec", "--spec", "tiny", "--set", text],
                        data="none"))
    for cmd in (["build", "--spec", "tiny"], ["validate", "--preset", "tiny", "--suite", "lattice"],
                ["grow", "--spec", "tiny", "--episodes", "4"]):
        for text in ("world.margin=-1", "search.angle_weight=abc", "nope=1", "validation.physics.tau=1e9",
                     "world.margin"):
            out.append(case("spec values", f"{cmd[0]} --set {text}", [*cmd, "--set", text, "--data-dir", "{data}"]))
    return out


# --- data dirs ----------------------------------------------------------------------------------
DATA_DIR_KINDS = ("missing", "a file", "FILE/sub", "empty string", "symlink loop", "dangling symlink", "read-only",
                  "unreadable")
READ_ONLY_READERS = {"verify", "transitions list", "plan list", "plan show", "plan explain", "plan predict",
                     "transitions summary"}


def _data_dir_expect(kind: str, n: str) -> str:
    if kind in ("a file", "FILE/sub", "empty string", "symlink loop"):
        return "refuse"
    if kind in ("missing", "dangling symlink"):  # a new data dir: nothing to list, or grow builds its parent
        return "either" if n in ("verify", "transitions list", "plan list", "dashboard", "grow") else "refuse"
    if kind == "read-only":
        return "ok" if n in READ_ONLY_READERS else "either"
    return "refuse"  # unreadable


def data_dirs(quick: bool) -> list[dict]:
    out = []
    for kind in DATA_DIR_KINDS:
        for cmd in COMMANDS:
            n = " ".join(cmd)
            if n == "spec" or (n == "build" and kind in ("missing", "dangling symlink")):
                continue  # spec takes no data dir; a build into a new dir is the whole build (the kills' runs)
            if quick and n not in ("verify", "plan list", "build", "validate"):
                continue
            argv = [*cmd, *REQUIRED.get(n, []), "--data-dir", "{dd}"]
            out.append(case("data dirs", f"{n} --data-dir {kind}", argv, _data_dir_expect(kind, n), setup="data_dir",
                            kind=kind, drop_caps=kind in ("read-only", "unreadable"), timeout=900))
    out.append(case("data dirs", "RPLAN_DATA_DIR a file", ["verify"], setup="data_dir", kind="a file",
                    env_dd="RPLAN_DATA_DIR"))
    out.append(case("data dirs", "RPLAN_DATA_DIR empty, ./data missing", ["plan", "list"], "either", data="none",
                    env={"RPLAN_DATA_DIR": ""}))
    return out


# --- unknown ids ----------------------------------------------------------------------------------
def unknown_ids() -> list[dict]:
    refs = {"deadbeef": "no such id", "": "empty", "../..": "a parent path", "/etc": "a system dir",
            "{dataset}": "a dataset's id for a plan", "{run}": "a run's path", "{data}/plans/{plan}/plan.json":
            "a plan's file", "0": "one-character prefix", "{plan}x": "id plus a character"}
    out = []
    for ref, what in refs.items():
        for cmd in (["plan", "show"], ["plan", "explain"], ["plan", "export"], ["plan", "predict"]):
            rest = REQUIRED[" ".join(cmd)][1:]
            out.append(case("ids", f"{' '.join(cmd)} {what}", [*cmd, ref, *rest, "--data-dir", "{data}"]))
        out.append(case("ids", f"validate --plan {what}", ["validate", "--preset", "tiny", "--plan", ref, "--suite",
                                                           "lattice", "--data-dir", "{data}"]))
    for ref, what in {"deadbeef": "no such id", "../..": "a parent path", "{plan}": "a plan's id for a dataset",
                      "/etc/passwd": "a system file", "{dataset}x": "id plus a character"}.items():
        out.append(case("ids", f"transitions summary {what}", ["transitions", "summary", ref, "--data-dir", "{data}"]))
        out.append(case("ids", f"verify {what}", ["verify", ref, "--data-dir", "{data}"],
                        "either" if ref == "{plan}" else "refuse", codes=(1, 2)))
    for parent in ("nope", "tiny:nope", "nope:radius", ":", "tiny:", "radius:radius:radius"):
        out.append(case("ids", f"grow --parent {parent!r}", ["grow", "--spec", "tiny", "--parent", parent,
                                                             "--episodes", "4", "--data-dir", "{data}"]))
    return out


# --- --configs files ------------------------------------------------------------------------------
ROW = "0,0,0,20,0,60,20"
CONFIGS = {
    "header only": CONFIG_HEADER + "\n", "zero bytes": "", "missing column goal_y": "robot_x,robot_y,heading_deg,"
    "box_x,box_y,goal_x\n0,0,0,20,0,60\n", "renamed column": CONFIG_HEADER.replace("goal_y", "goal_z") + "\n" + ROW + "\n",
    "unknown extra column": CONFIG_HEADER + ",colour\n" + ROW + ",red\n", "10 fields": CONFIG_HEADER + "\n" + ROW + ",8,9,10\n",
    "6 fields": CONFIG_HEADER + "\n0,0,0,20,0,60\n", "text in robot_x": CONFIG_HEADER + "\nabc,0,0,20,0,60,20\n",
    "True in robot_x": CONFIG_HEADER + "\nTrue,0,0,20,0,60,20\n", "inf in box_x": CONFIG_HEADER + "\n0,0,0,inf,0,60,20\n",
    "nan in goal_x": CONFIG_HEADER + "\n0,0,0,20,0,nan,20\n", "empty field": CONFIG_HEADER + "\n0,,0,20,0,60,20\n",
    "huge robot_y": CONFIG_HEADER + "\n0,1e300,0,20,0,60,20\n", "duplicate column": CONFIG_HEADER + ",robot_x\n" + ROW + ",1\n",
    "goal on the box": CONFIG_HEADER + "\n0,0,0,20,0,20,0\n", "binary garbage": "\x00\x01\x02PAR1\xff" * 20,
    "semicolons": CONFIG_HEADER.replace(",", ";") + "\n" + ROW.replace(",", ";") + "\n",
    "quoted numbers": CONFIG_HEADER + '\n"0","0","0","20","0","60","20"\n',
}


def configs(quick: bool) -> list[dict]:
    out = [case("configs", f"--configs {name}", ["validate", "--preset", "tiny", "--configs", "{work}/c.csv",
                                                 "--data-dir", "{data}"], "either" if name == "quoted numbers"
                else "refuse", setup="configs", text=text) for name, text in CONFIGS.items()]
    for name, path in {"missing file": "{work}/nope.csv", "a directory": "{work}", "wrong extension": "{work}/c.txt",
                       "parquet with strings": "{work}/s.parquet", "parquet missing a column": "{work}/m.parquet",
                       "not parquet with .parquet name": "{work}/g.parquet"}.items():
        out.append(case("configs", f"--configs {name}", ["validate", "--preset", "tiny", "--configs", path,
                                                         "--data-dir", "{data}"], setup="configs", text=ROW))
    return out


# --- preparation and the checks after -------------------------------------------------------------
def prepare(c: dict, env: dict) -> dict:
    work, data = env["work"], env["data"]
    (work / "states.csv").write_text(STATES_CSV)
    ids = env["ids"]
    got = {"plan": ids["plan"], "dataset": ids["dataset"], "run": str(data / ids["run"]), "dd": str(data)}
    setup = c.get("setup")
    if setup == "bad_specs":
        (work / "bad.toml").write_text("name = [unclosed\n")
        (work / "empty.toml").write_text("")
    elif setup == "shadow_dir":
        (work / "shadow" / "tiny").mkdir(parents=True)
    elif setup == "configs":
        write_configs(work, c["text"])
    elif setup == "data_dir":
        got["dd"] = make_data_dir(c["kind"], work, data)
        if c.get("env_dd"):
            c["env"] = {c["env_dd"]: got["dd"]}
    return got


def write_configs(work: Path, text: str) -> None:
    (work / "c.csv").write_text(text, encoding="latin-1")
    (work / "c.txt").write_text(CONFIG_HEADER + "\n" + ROW + "\n")
    cols = CONFIG_HEADER.split(",")
    pd.DataFrame([["a"] * 7], columns=cols).to_parquet(work / "s.parquet")
    pd.DataFrame([[0.0] * 6], columns=cols[:6]).to_parquet(work / "m.parquet")
    (work / "g.parquet").write_text(CONFIG_HEADER + "\n" + ROW + "\n")


def make_data_dir(kind: str, work: Path, data: Path) -> str:
    if kind == "missing":
        return str(work / "new" / "data")
    if kind == "a file":
        (work / "f").write_text("user's file\n")
        return str(work / "f")
    if kind == "FILE/sub":
        (work / "FILE").write_text("user's file\n")
        return str(work / "FILE" / "sub")
    if kind == "empty string":
        return ""
    if kind == "symlink loop":
        (work / "L").symlink_to(work / "L")
        return str(work / "L")
    if kind == "dangling symlink":
        (work / "D").symlink_to(work / "gone")
        return str(work / "D")
    mode = 0o555 if kind == "read-only" else 0o000
    for p in [data, *data.rglob("*")]:
        if p.is_dir() and not p.is_symlink():
            p.chmod(mode if kind == "read-only" or p == data else p.stat().st_mode)
        elif p.is_file() and kind == "read-only":
            p.chmod(0o444)
    return str(data)


def after(c: dict, env: dict, prep: dict, r: dict) -> dict:
    data = env["data"]
    if c.get("setup") == "data_dir" and c["kind"] in ("read-only", "unreadable") and data.exists():
        for p in [data, *data.rglob("*")] if c["kind"] == "read-only" else [data]:
            p.chmod(p.stat().st_mode | stat.S_IWUSR | stat.S_IRUSR | (stat.S_IXUSR if p.is_dir() else 0))
    return {}


def cases(ctx: dict, quick: bool) -> list[dict]:
    out = command_line() + spec_values(quick) + data_dirs(quick) + unknown_ids() + configs(quick)
    return out[::3] if quick else out
