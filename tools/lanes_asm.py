"""Whether the multi-run engine's loops run on vectors: its compiled code, counted.

Compiles zswarm/sim/lanes.py afresh (numba's cache in a temporary
directory: cached code cannot be inspected) and prints, per compiled
function, its floating-point arithmetic instructions (add, sub, mul, div,
sqrt, min, max, compare) packed (`pd`) and scalar (`sd`), its packed 64-bit
integer ones (`vp...q`: step 4's comparisons of squared-distance bits,
stamps, the random numbers), and how many instructions use 512-bit (zmm),
256-bit (ymm) and 128-bit (xmm) registers.
Packed square roots and divisions on zmm registers mean step 7's terms of 8
runs take one instruction each (docs/performance.md, "The multi-run engine").

Usage: python tools/lanes_asm.py [--show FUNCTION]   (--show prints that function's assembly)
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile

FUNCTIONS = ("_neighbours", "_fix_row", "_repulsion", "_run_block", "_move_targets")
ARITH = r"v?(add|sub|mul|div|sqrt|min|max|cmp[a-z]*)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--show", choices=FUNCTIONS, help="print this function's assembly too")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        os.environ["NUMBA_CACHE_DIR"] = cache  # before numba is imported
        from zswarm.core.state import initial_world
        from zswarm.params import Params
        from zswarm.sim import lanes

        params = [Params(k=20, seed=s) for s in range(lanes.LANES)]
        lanes.run([initial_world(p) for p in params], params, 3)
        print("| function | packed pd | scalar sd | sqrtpd, divpd | packed integer q | zmm | ymm | xmm |")
        print("|---|---|---|---|---|---|---|---|")
        for name in FUNCTIONS:
            asm = "\n".join(getattr(lanes, name).inspect_asm().values())
            code = [line for line in asm.splitlines() if line.startswith("\t") and not line.startswith("\t.")]
            packed = sum(bool(re.match(rf"\t{ARITH}pd\b", line)) for line in code)
            scalar = sum(bool(re.match(rf"\t{ARITH}sd\b", line)) for line in code)
            heavy = sum(bool(re.match(r"\tv(sqrt|div)pd\b", line)) for line in code)
            integer = sum(
                bool(re.match(r"\tvp(add|sub|mull|max|min|cmp[a-z]*|and|or|xor|srl|sll)q\b", line))
                for line in code
            )
            regs = [sum(f"%{r}" in line for line in code) for r in ("zmm", "ymm", "xmm")]
            print(
                f"| {name} | {packed} | {scalar} | {heavy} | {integer} | {regs[0]} | {regs[1]} | {regs[2]} |"
            )
            if args.show == name:
                print(asm, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
