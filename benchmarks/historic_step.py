"""The exported controller step as it was before its guards, built from this repository's history.

    python benchmarks/historic_step.py [--scenario paper-case-study] [--delay 3] [--calls 200000]

``closed_loop.py`` measures today's guarded step beside two baselines in one run: the pre-guard step
rebuilt from today's building blocks (``controller_step.pre_guard_controller_step``: what the guards
themselves cost), and this one, the step of commit ``PRE_GUARD_COMMIT`` -- the last commit before
the guards, the stuck check, the saturation and the safe command were added -- with that commit's
own code and defaults (what the step cost a user before them).

How: ``git archive`` writes that commit's tree into a temporary folder; a child Python process with
only that tree on its path builds the commit's closed loop of the scenario, takes the controller
step's inputs at the first sample of age ``delay`` after step 150 (that commit's own
``benchmarks/controller_step.py``, whose harness is the one used today), writes the step's C and the
harness ``main.c`` and prints the CasADi VM checksum of the outputs.  This process then compiles
that C with today's flags and runs it, so the two steps differ only in what they compute.
Needs git and the commit in the clone (a shallow clone does not have it: then no baseline).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
for _p in (HERE.parent, HERE):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from controller_step import callgrind_instructions, compile_harness, run_harness  # noqa: E402

PRE_GUARD_COMMIT = "db0e426"     # the parent of the commit that added the controller step's guards

CHILD = r"""
import json, sys
from pathlib import Path
tree, scenario, delay = sys.argv[1], sys.argv[2], int(sys.argv[3])
sys.path[:0] = [tree, tree + "/benchmarks"]
import controller_step as cs
from workbench.sim.closed_loop import build_closed_loop
from workbench.spec.scenario import load_scenario
import workbench
assert Path(workbench.__file__).resolve().is_relative_to(Path(tree).resolve()), workbench.__file__
cl = build_closed_loop(load_scenario(scenario))
f, args, n = cs.controller_inputs_at(cl, delay)
for spec in sys.argv[4:]:
    folder, calls, repeats = spec.split(":")
    Path(folder).mkdir(parents=True, exist_ok=True)
    cs.write_harness(f, args, Path(folder), int(calls), int(repeats))
print(json.dumps({"function": f.name(), "step": n, "inputs": list(f.name_in()),
                  "checksum_vm": cs.vm_checksum(f, args), "sz_w": int(f.sz_w())}))
"""


class HistoricStepUnavailable(RuntimeError):
    """The commit, git or the old code could not be used here."""


def write_historic_harnesses(folder: Path, builds: dict[str, tuple[int, int]], *, scenario: str = "paper-case-study",
                             delay: int = 3, commit: str = PRE_GUARD_COMMIT) -> dict:
    """``builds``: name -> (calls, repeats); writes ``folder/name/{main.c, <function>_bench.c}`` for
    each from the commit's own code; returns the child's JSON (function, step, inputs, checksum_vm)
    plus ``commit`` and the folders."""
    repo = HERE.parent
    tree = folder / "tree"
    tree.mkdir(parents=True, exist_ok=True)
    try:
        arch = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", commit], check=True,
                              capture_output=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        err = getattr(exc, "stderr", b"") or b""
        raise HistoricStepUnavailable(f"git archive {commit}: {err.decode(errors='replace').strip() or exc}") from exc
    subprocess.run(["tar", "-x", "-C", str(tree)], input=arch.stdout, check=True)
    specs = [f"{folder / name}:{calls}:{repeats}" for name, (calls, repeats) in builds.items()]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(tree)
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tree), scenario, str(delay), *specs], cwd=tree, env=env,
                          capture_output=True, text=True)
    if proc.returncode:
        raise HistoricStepUnavailable(f"the step of {commit} could not be built:\n{proc.stderr[-2000:]}")
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    info.update(commit=commit, folders={name: str(folder / name) for name in builds})
    return info


class HistoricStep:
    """The commit's step, built once: ``time()`` runs its timing harness, ``instructions()`` its
    instructions per call (two builds of 500 and 1500 calls, the difference over 1000: start-up and
    checksum cancel, as ``controller_step.callgrind_per_call``)."""

    def __init__(self, folder: Path, *, scenario: str = "paper-case-study", delay: int = 3, calls: int = 200_000,
                 repeats: int = 5, commit: str = PRE_GUARD_COMMIT):
        self.info = write_historic_harnesses(folder, {"time": (calls, repeats), "cg500": (500, 1), "cg1500": (1500, 1)},
                                             scenario=scenario, delay=delay, commit=commit)
        fn = self.info["function"]
        self.exe = {name: compile_harness(Path(d), fn) for name, d in self.info["folders"].items()}

    def time(self) -> dict:
        return run_harness(self.exe["time"], self.info["checksum_vm"])

    def instructions(self) -> float | None:
        import shutil
        if shutil.which("valgrind") is None:
            return None
        return (callgrind_instructions(self.exe["cg1500"]) - callgrind_instructions(self.exe["cg500"])) / 1000.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-case-study")
    ap.add_argument("--delay", type=int, default=3)
    ap.add_argument("--calls", type=int, default=200_000)
    ap.add_argument("--commit", default=PRE_GUARD_COMMIT)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="uuvwb-historic-") as tmp:
        try:
            st = HistoricStep(Path(tmp), scenario=a.scenario, delay=a.delay, calls=a.calls, commit=a.commit)
        except HistoricStepUnavailable as exc:
            print(f"historic step unavailable: {exc}", file=sys.stderr)
            return 2
        r = st.time()
        ins = st.instructions()
    print(f"controller step of {a.commit} at step {st.info['step']} (d = {a.delay}): {r['ns_median']:.0f} ns/call "
          f"[{r['ns_min']:.0f}, {r['ns_max']:.0f}], {ins if ins is None else round(ins)} instructions a call; "
          f"checksum matches that commit's VM: {r['matches_vm']}")
    return 0 if r["matches_vm"] else 1


if __name__ == "__main__":
    sys.exit(main())
