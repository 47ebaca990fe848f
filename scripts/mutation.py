"""Mutation testing of the modules whose tests must notice a broken line (mutmut 3).

Each group mutates a few modules and runs only the tests that are about them (a whole-suite run
per mutant would take hours on a shared 2-core machine). A group runs in a scratch copy of the
repository (``--workdir``, default a folder under the system temporary directory), so the work
tree is never touched and groups can be re-run independently; mutmut's own cache there makes a
second run only redo the mutants whose functions or tests changed.

    python scripts/mutation.py                 # every group
    python scripts/mutation.py link pid        # some groups
    python scripts/mutation.py --list          # the groups, their modules and tests
    python scripts/mutation.py link --fresh    # forget mutmut's cache for the group

Prints, per group, killed / survived / timeout / other, and the score killed / (killed +
survived) with the survivors' names (``mutmut show NAME`` in the group's folder shows the diff).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Group:
    """Modules to mutate (paths under needlebot/), the tests that cover them and a pytest
    ``-k`` expression that leaves out the tests too slow to run once per mutant (they still
    run in the suite)."""

    modules: tuple[str, ...]
    tests: tuple[str, ...]
    keep: str = ""


GROUPS: dict[str, Group] = {
    "kinematics": Group(
        ("kinematics.py",), ("tests/test_kinematics.py", "tests/test_kinematics_properties.py")
    ),
    "link": Group(
        tuple(
            f"link/{m}.py"
            for m in ("channel", "estimator", "playout", "packets", "link", "presets")
        ),
        (
            "tests/link/test_channel.py",
            "tests/link/test_channel_properties.py",
            "tests/link/test_estimator.py",
            "tests/link/test_playout.py",
            "tests/link/test_presets.py",
            "tests/link/test_packets.py",
            "tests/link/test_link.py",
            "tests/link/test_link_parts.py",
        ),
    ),
    "mpc_delay": Group(
        ("controllers/mpc/delay.py",),
        (
            "tests/controllers/test_mpc_delay_learning.py",
            "tests/controllers/test_mpc_delay.py",
            "tests/controllers/test_mpc_fastpath.py",
        ),
    ),
    "mpc_fastpath": Group(
        ("controllers/mpc/fastpath.py",),
        (
            "tests/controllers/test_mpc_fastpath.py",
            "tests/controllers/test_mpc_delay_learning.py",
            "tests/controllers/test_mpc_delay.py",
        ),
    ),
    "qp_problem": Group(
        ("controllers/qp/problem.py",),
        (
            "tests/controllers/test_qp_problem.py",
            "tests/controllers/test_qp.py",
            "tests/controllers/test_mpc.py",
        ),
    ),
    "arx": Group(
        ("identification/arx.py",),
        ("tests/identification/test_arx.py", "tests/identification/test_arx_properties.py"),
    ),
    "estimation": Group(
        ("identification/estimation.py",),
        ("tests/identification/test_estimation.py", "tests/identification/test_identification.py"),
        # the identification of the MuJoCo plant (a module fixture) and the CLI run take seconds
        keep="not plant and not identify_command and not end_stop",
    ),
    "pid": Group(
        ("controllers/pid.py",),
        ("tests/controllers/test_pid.py", "tests/controllers/test_pid_terms.py"),
    ),
}

#: Copied next to the package: the robot model and the experiment files it loads at import.
_COPY = ("needlebot", "tests", "models", "experiments", "pyproject.toml")


def _config(group: Group) -> str:
    tests = [t for t in group.tests if (ROOT / t).exists()]
    if group.keep:
        tests += ["-k", group.keep]
    lines = [
        "",
        "[tool.mutmut]",
        'source_paths = ["needlebot"]',
        f"only_mutate = {json.dumps(['needlebot/' + m for m in group.modules])}",
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}",
        # -x: a mutant is killed at its first failing test; slow tests are for the suite.
        'pytest_add_cli_args = ["-x", "-q", "-p", "no:cacheprovider", "-m", "not slow"]',
        'also_copy = ["models", "experiments"]',
        "use_git_change_detection = false",
        "",
    ]
    return "\n".join(lines)


def _prepare(name: str, group: Group, workdir: Path, fresh: bool) -> Path:
    where = workdir / name
    if fresh and where.exists():
        shutil.rmtree(where)
    where.mkdir(parents=True, exist_ok=True)
    for item in _COPY:
        src, dst = ROOT / item, where / item
        if src.is_dir():
            shutil.copytree(
                src, dst, dirs_exist_ok=True, ignore=shutil.ignore_patterns("__pycache__", "_data")
            )
        else:
            shutil.copy2(src, dst)
    (where / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text() + _config(group))
    return where


def _mutmut(where: Path, *args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("mutmut")
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run(
        [str(exe), *args], cwd=where, env=env, text=True, capture_output=True, check=False
    )


def run_group(name: str, workdir: Path, fresh: bool, children: int) -> dict[str, object]:
    """Run mutmut on one group; returns its counts, score and survivors."""
    where = _prepare(name, GROUPS[name], workdir, fresh)
    run = _mutmut(where, "run", "--max-children", str(children))
    (where / "mutmut-run.log").write_text(run.stdout + run.stderr)
    if run.returncode != 0:
        raise SystemExit(f"mutation: mutmut run failed for {name}; see {where}/mutmut-run.log")
    _mutmut(where, "export-cicd-stats")
    stats = json.loads((where / "mutants" / "mutmut-cicd-stats.json").read_text())
    results = _mutmut(where, "results").stdout.splitlines()
    survivors = [ln.split(":")[0].strip() for ln in results if ln.strip().endswith(": survived")]
    killed, survived = int(stats["killed"]), int(stats["survived"])
    score = killed / (killed + survived) if killed + survived else float("nan")
    return {"group": name, "where": str(where), "score": score, "survivors": survivors, **stats}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "groups", nargs="*", help=f"groups to run (default all: {', '.join(GROUPS)})"
    )
    parser.add_argument(
        "--workdir", type=Path, default=Path(tempfile.gettempdir()) / "needlebot-mutation"
    )
    parser.add_argument("--fresh", action="store_true", help="forget mutmut's cache of the groups")
    parser.add_argument("--children", type=int, default=1, help="mutants run at once (default 1)")
    parser.add_argument("--list", action="store_true", help="list the groups and exit")
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")
    args = parser.parse_args(argv)
    if args.list:
        for name, g in GROUPS.items():
            print(f"{name}: {', '.join(g.modules)} <- {', '.join(g.tests)}")
        return 0
    unknown = sorted(set(args.groups) - set(GROUPS))
    if unknown:
        parser.error(f"unknown group(s) {', '.join(unknown)} (known: {', '.join(GROUPS)})")
    out = []
    for name in args.groups or list(GROUPS):
        r = run_group(name, args.workdir, args.fresh, args.children)
        out.append(r)
        print(
            f"{name}: killed {r['killed']}, survived {r['survived']}, timeout {r['timeout']}, "
            f"suspicious {r['suspicious']}, no tests {r['no_tests']}, skipped {r['skipped']}: "
            f"score {r['score']:.0%}",
            flush=True,
        )
        for s in r["survivors"]:  # type: ignore[union-attr]
            print(f"  survived: {s}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
