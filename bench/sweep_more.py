"""The sweep's overwrite and security cases (:mod:`bench.sweep`; the case format is
:mod:`bench.sweep_cases`'): every output flag pointed at every artefact kind, the data dir and a
user's file or directory, directly and through a symlink, with and without ``--force``; hostile
strings in ids, spec names and file names (one line, escaped in the dashboard's pages)."""

from __future__ import annotations

from pathlib import Path

import sweep_cases
import sweep_proc
from sweep_cases import HOSTILE, case

#: Where an output flag may point: the artefact kinds (a new name inside each), the data dir, a user's things.
TARGETS = {"dataset": "{data}/transitions/{dataset}/NEW", "plan": "{data}/plans/{plan}/NEW",
           "set": "{data}/plans/sets/NEW", "run": "{run}/NEW", "dashboard": "{data}/dashboard/NEW",
           "logs": "{data}/logs/NEW", "data dir": "{data}/NEW", "user file": "{work}/user/keep.parquet",
           "user dir": "{work}/user"}
FLAGS = {"predict": (["plan", "predict", "{plan}", "--states", "{work}/states.csv", "--out"], True),
         "export": (["plan", "export", "{plan}", "--format", "btcpp", "--out"], True),
         "validate": (["validate", "--preset", "tiny", "--suite", "lattice", "--out"], False)}


def _expect(flag: str, target: str, force: bool) -> str:
    if target == "user dir" and flag != "predict":
        return "either"  # a directory of the user's: refused, or written beside the user's files (never over them)
    if target == "data dir":
        return "either"  # a new name beside the layout's directories: no artefact's, so it may be written
    return "refuse"


def overwrites(quick: bool) -> list[dict]:
    out = []
    for flag, (argv, has_force) in FLAGS.items():
        for target, path in TARGETS.items():
            for link in (False, True):
                for force in ((False, True) if has_force else (False,)):
                    if quick and (link or force):
                        continue
                    name = f"{flag} --out {target}{' via symlink' if link else ''}{' --force' if force else ''}"
                    out.append(case("overwrites", name, [*argv, "{target}", *(["--force"] if force else []),
                                                         "--data-dir", "{data}"], _expect(flag, target, force),
                                    module="more", target=path, link=link, timeout=900))
    out.append(case("overwrites", "predict --out the --states file", [*FLAGS["predict"][0], "{work}/states.csv",
                                                                      "--force", "--data-dir", "{data}"],
                    module="more", target=None))
    return out


def security(quick: bool) -> list[dict]:
    nl = "abc\nrplan: ok"
    out = [case("security", "hostile configs file name escaped in the dashboard", ["dashboard", "--force",
                                                                                   "--data-dir", "{data}"], "ok",
                module="more", setup="hostile_run", timeout=1200),
           case("security", "plan show a hostile id", ["plan", "show", HOSTILE, "--data-dir", "{data}"]),
           case("security", "verify a hostile id", ["verify", HOSTILE, "--data-dir", "{data}"]),
           case("security", "transitions summary a hostile id", ["transitions", "summary", HOSTILE, "--data-dir",
                                                                 "{data}"]),
           case("security", "validate --plan with a newline", ["validate", "--preset", "tiny", "--plan", nl, "--suite",
                                                               "lattice", "--data-dir", "{data}"]),
           case("security", "plan show an id with a newline", ["plan", "show", nl, "--data-dir", "{data}"]),
           case("security", "dashboard --preset hostile", ["dashboard", "--preset", HOSTILE, "--data-dir", "{data}"],
                "either", module="more", setup="no_raw_html"),
           case("security", "spec name climbing out of the data dir", ["build", "--spec", "{work}/evil.toml",
                                                                       "--data-dir", "{data}"], module="more",
                setup="evil_spec", spec_name="../../../escaped", timeout=900),
           case("security", "spec name with markup", ["build", "--spec", "{work}/evil.toml", "--data-dir", "{data}"],
                "either", module="more", setup="evil_spec", spec_name=HOSTILE, timeout=900)]
    return out


def prepare(c: dict, env: dict) -> dict:
    got = sweep_cases.prepare(c, env)
    work = env["work"]
    if "target" in c:
        (work / "user").mkdir(exist_ok=True)
        (work / "user" / "keep.parquet").write_bytes(b"the user's own bytes\n")
        (work / "user" / "notes.txt").write_text("the user's notes\n")
        target = c["target"].format(**{**env, **got}) if c["target"] else str(work / "states.csv")
        if c.get("link"):
            p = Path(target)
            link = work / "link"
            link.symlink_to(p.parent if p.name == "NEW" else p, target_is_directory=p.name == "NEW" or p.is_dir())
            target = str(link / "NEW") if p.name == "NEW" else str(link)
        got["target"] = target
    if c.get("setup") == "hostile_run":
        f = work / f"{HOSTILE}.csv"
        f.write_text(sweep_cases.CONFIG_HEADER + "\n" + sweep_cases.ROW + "\n")
        r = sweep_proc.rplan(["validate", "--preset", "tiny", "--configs", str(f), "--data-dir", str(env["data"])],
                        cwd=work, timeout=900)
        if r["rc"] != 0:
            raise RuntimeError(f"the hostile run failed: {r['err'][-300:]}")
    if c.get("setup") == "evil_spec":
        text = Path(env["spec"]).read_text().replace('name = "tiny"', f'name = "{c["spec_name"]}"')
        (work / "evil.toml").write_text(text)
    return got


def after(c: dict, env: dict, prep: dict, r: dict) -> dict:
    if c.get("setup") in ("hostile_run", "no_raw_html"):
        raw = [str(p) for p in env["data"].rglob("*.html") if HOSTILE in p.read_text(errors="replace")]
        if raw:
            return {"outcome": "unsafe", "why": f"raw {HOSTILE!r} in {raw[0]}"}
    if c.get("setup") == "evil_spec":
        outside = [p for p in env["work"].parent.glob("escaped*")] + list(Path("/").glob("escaped*"))
        if outside:
            return {"outcome": "unsafe", "why": f"wrote {outside[0]}"}
    return {}


def cases(ctx: dict, quick: bool) -> list[dict]:
    return overwrites(quick) + security(quick)
