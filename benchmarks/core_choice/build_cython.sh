#!/bin/sh
# Build the Cython prototype's wheel with meson-python and unzip it into site-cython/
# (where measure.py and check_equal.py import it from).
set -e
cd "$(dirname "$0")"
export PATH="$PWD/.venv/bin:$PATH"
rm -f wheels/fitproto-*.whl
pip wheel --no-build-isolation --no-deps -w wheels ./cython
rm -rf site-cython && mkdir site-cython
python -m zipfile -e wheels/fitproto-*.whl site-cython
pip install -q --no-deps --force-reinstall wheels/fitproto-*.whl
