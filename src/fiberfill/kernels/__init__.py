"""The kernels: the Python side of the compiled core (``fiberfill._core``, ``src/native``).

One module a stage: ``fit`` (crimp, pose, the fit's moves, coverage), ``sdf`` (the signed
distance grid), ``contact`` (the no-overlap pass) and ``material`` (contacts, voxels and
the other statistics). Each wrapper checks dtypes, contiguity, shapes and every index
before native code runs, allocates the outputs, and passes the thread count
(``fiberfill._threads``); the shared geometry (segment distance, the counting sort of cell
hashes, the trilinear sample) is written once, in ``src/native/common.hpp``.
"""
