"""Callgrind count of the Cython fit with the C++ port's NaN/overflow guards added
(nan_guards.patch): does the guards' cost explain the C++ port's larger count?

    cp -r cython /tmp/fitnan && (cd /tmp/fitnan && patch -p0 fitproto/_fit.pyx < \
        /work/proto/experiments/nan_guards.patch && PATH=/work/proto/.venv/bin:$PATH \
        meson setup b . && meson compile -C b && mkdir -p site/fitproto && \
        cp fitproto/__init__.py b/_fit*.so site/fitproto/)
    valgrind --tool=callgrind --instr-atstart=no --callgrind-out-file=/tmp/fitnan/cg.out \
        /work/main/.venv/bin/python experiments/cg_nan_guards.py
    grep totals /tmp/fitnan/cg.out.1
"""

import ctypes
import sys

sys.path.insert(0, "/tmp/fitnan/site")
sys.path.insert(1, "/work/proto")
import fitproto  # noqa: E402
import impls  # noqa: E402

assert fitproto.__file__.startswith("/tmp/fitnan")
cg = ctypes.CDLL("/work/proto/cg/cgctl.so")
a = impls.load_args()


def run(b):
    return fitproto.fit_fibers(*[b[k] for k in impls.NAMES])


run(impls.fresh(a))
b = impls.fresh(a)
cg.cg_start()
run(b)
cg.cg_stop()
