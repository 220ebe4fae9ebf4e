"""Where the generated C spends its instructions, per CasADi Function block (callgrind).

    python benchmarks/instructions.py [--scenario paper-case-study] [--what chunk|step|both] [--top 15]

Instruction counts do not depend on what else the machine runs (unlike times on this shared
2-core machine), so they are the numbers to compare two versions of the code by.

* chunk: the closed-loop chunk (workbench.sim.native, CHUNK samples chained) as a standalone
  program over one whole run of the scenario (its samples in whole chunks), compiled with the
  simulation library's flags plus ``-g`` -- with AVX2 where the library has AVX-512
  (``native.CALLGRIND_FLAGS``: valgrind runs no AVX-512 instruction, so on such a machine the
  counts are those of the AVX2 build, which spills more);
* step: the exported controller step at the benchmark's sample (benchmarks/controller_step.py,
  d = 3), compiled with the export's flags (``buildcache.OPT_FLAGS``).

Each C function is named by the CasADi Function it was generated from (the comment CasADi writes
above it; "switch" is a Switch of ``workbench.control.branches.call_if``); the ``own`` count is
the function's own instructions (what gcc inlined into it included, e.g. the element-wise loops
and copies of an MX body), libm's sin/cos under their own names.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path


HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from workbench.base import buildcache as codegen  # noqa: E402
from workbench.sim import native  # noqa: E402

CHUNK_MAIN = r"""
#include <stdio.h>
#include "chunk.h"
static const casadi_real U[] = {{{U}}};
static casadi_real z[] = {{{z0}}};
static casadi_real z2[{nz}];
static casadi_real out[{nout}];
static const casadi_real* arg[{sz_arg}];
static casadi_real* res[{sz_res}];
static casadi_int iw[{sz_iw}];
static casadi_real w[{sz_w}];
int main(void) {{
  int c, i;
  double s = 0;
  for (c = 0; c < {chunks}; ++c) {{
    arg[0] = z; arg[1] = U + (long)c * {per_chunk}; res[0] = z2; res[1] = out;
    if (closed_loop_chunk(arg, res, iw, w, 0)) return 1;
    for (i = 0; i < {nz}; ++i) z[i] = z2[i];
    for (i = 0; i < {nout}; ++i) s += out[i];
  }}
  printf("%.17g\n", s);
  return 0;
}}
"""


def block_names(c_source: str) -> dict[str, str]:
    """casadi_f<k> -> the CasADi Function it was generated from (CasADi's comment above it)."""
    return {m.group(2): m.group(1) for m in
            re.finditer(r"/\* (\w+):\([^\n]*\*/\s*\n(?:static )?int casadi_(f\d+)\(", c_source)}


def callgrind_blocks(exe: Path, c_path: Path, folder: Path) -> tuple[int, dict[str, int]]:
    """(total instructions, own instructions per block name) of one run of ``exe``."""
    out = folder / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe)], check=True,
                   capture_output=True)
    rep = subprocess.run(["callgrind_annotate", "--inclusive=no", "--threshold=100", "--auto=no", str(out)],
                         check=True, capture_output=True, text=True).stdout
    names = block_names(c_path.read_text())
    total = int(re.search(r"([\d,]+)\s+(?:\([^)]*\)\s+)?PROGRAM TOTALS", rep).group(1).replace(",", ""))
    blocks: dict[str, int] = defaultdict(int)
    for line in rep.splitlines():
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?(\S+):(\S+)", line)
        if not m:
            continue
        fn = m.group(3).split("'")[0].split(".")[0]
        k = re.sub(r"^\w+?_(f\d+)$", r"\1", fn)
        label = names.get(k, fn)
        if label.startswith("__"):      # libm: __sincos_fma, __cos_fma, ... -> sincos, cos
            label = "libm " + label.strip("_").split("_")[0]
        blocks[label] += int(m.group(1).replace(",", ""))
    return total, dict(blocks)


def _compile(cc: str, flags, sources, exe: Path) -> None:
    flags = [f for f in flags if f not in ("-fPIC", "-fno-semantic-interposition")]
    subprocess.run([cc, *codegen.STRICT_FLAGS, *flags, "-g", *map(str, sources), "-o", str(exe), "-lm"], check=True,
                   capture_output=True)


def profile_chunk(cl, folder: Path) -> dict:
    """The chunk over the run's whole chunks: instructions per sample, per block."""
    f = native.chunk_function(cl, native.CHUNK)
    U, z0 = cl.inputs(), cl.initial_state()
    chunks = U.shape[1] // native.CHUNK
    if chunks < 1:
        raise ValueError(f"the run has fewer than {native.CHUNK} samples")
    codegen.generate_sources([f], "chunk", folder)
    main = CHUNK_MAIN.format(U=", ".join(repr(float(v)) for v in U[:, :chunks * native.CHUNK].ravel(order="F")),
                             z0=", ".join(repr(float(v)) for v in z0), nz=z0.size, nout=f.nnz_out(1),
                             sz_arg=f.sz_arg() + 1, sz_res=f.sz_res() + 1, sz_iw=f.sz_iw() + 1, sz_w=f.sz_w() + 1,
                             chunks=chunks, per_chunk=U.shape[0] * native.CHUNK)
    (folder / "main.c").write_text(main)
    _compile(codegen.find_compiler(), native.CALLGRIND_FLAGS, [folder / "main.c", folder / "chunk.c"], folder / "bench")
    total, blocks = callgrind_blocks(folder / "bench", folder / "chunk.c", folder)
    return {"what": "chunk", "per": "sample", "count": chunks * native.CHUNK, "total": total, "blocks": blocks,
            "flags": list(native.CALLGRIND_FLAGS)}


def profile_step(cl, folder: Path, calls: int = 5000) -> dict:
    """The exported controller step: instructions per call, per block."""
    from controller_step import controller_inputs_at, write_harness
    f, args, n_at = controller_inputs_at(cl, 3)
    write_harness(f, args, folder, calls, 1)
    _compile(codegen.find_compiler(), codegen.OPT_FLAGS, [folder / "main.c", folder / f"{f.name()}_bench.c"],
             folder / "bench")
    total, blocks = callgrind_blocks(folder / "bench", folder / f"{f.name()}_bench.c", folder)
    blocks["controller_step"] = blocks.pop(f.name(), 0) + blocks.pop("controller_step", 0)
    return {"what": "controller step", "per": "call", "count": calls, "total": total, "blocks": blocks,
            "step": n_at, "flags": list(codegen.OPT_FLAGS)}


def print_profile(p: dict, top: int) -> None:
    n = p["count"]
    print(f"{p['what']}: {p['total'] / n:.0f} instructions a {p['per']} ({p['total'] / 1e6:.1f} M over {n}; "
          f"flags {' '.join(p['flags'])})")
    for name, v in sorted(p["blocks"].items(), key=lambda kv: -kv[1])[:top]:
        print(f"  {v / n:9.0f}  {100 * v / p['total']:5.1f} %  {name}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-case-study")
    ap.add_argument("--what", choices=("chunk", "step", "both"), default="both")
    ap.add_argument("--top", type=int, default=15)
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        print("needs valgrind (callgrind) on PATH", file=sys.stderr)
        return 2
    if not codegen.compiler_available():
        print("no C compiler", file=sys.stderr)
        return 2
    from workbench.sim.closed_loop import build_closed_loop
    from workbench.spec.scenario import load_scenario
    cl = build_closed_loop(load_scenario(a.scenario))
    with tempfile.TemporaryDirectory(prefix="uuvwb-instr-") as tmp:
        if a.what in ("chunk", "both"):
            (Path(tmp) / "chunk").mkdir()
            print_profile(profile_chunk(cl, Path(tmp) / "chunk"), a.top)
        if a.what in ("step", "both"):
            (Path(tmp) / "step").mkdir()
            print_profile(profile_step(cl, Path(tmp) / "step"), a.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
