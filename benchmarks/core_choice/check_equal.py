"""Bit-identity of each implementation with numba on the replayed bunny fit.
Run: /work/main/.venv/bin/python check_equal.py [impl ...]"""

import sys

import impls
import numpy as np

a = impls.load_args()
ref = impls.numba_impl()(impls.fresh(a), 1)
names = sys.argv[1:] or ["cython", "cython-pythreads"]
ok = True
for name in names:
    run = impls.IMPLS[name]()
    for threads in (1, 2):
        got = run(impls.fresh(a), threads)
        eq = [np.array_equal(x, y) for x, y in zip(ref, got)]
        ok &= all(eq)
        print(
            f"{name:17s} threads={threads}: points {eq[0]} moves {eq[1]} status {eq[2]} "
            f"hist {eq[3]}  (moved points differ: "
            f"{int((ref[0] != got[0]).any(axis=1).sum())})"
        )
# The grid as float64 too (the fused type's other branch; numba compiles it once).
a64 = dict(a, values=a["values"].astype(np.float64))
ref64 = impls.numba_impl()(impls.fresh(a64), 1)
for name in names:
    got = impls.IMPLS[name]()(impls.fresh(a64), 1)
    eq = [np.array_equal(x, y) for x, y in zip(ref64, got)]
    ok &= all(eq)
    print(f"{name:17s} float64 grid: points {eq[0]} moves {eq[1]} status {eq[2]} hist {eq[3]}")
print("moves total", int(ref[1].sum()), "status counts", np.bincount(ref[2]).tolist())
print("ALL EQUAL" if ok else "MISMATCH")
sys.exit(0 if ok else 1)
