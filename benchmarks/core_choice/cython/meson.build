# fitproto: fiberfill's fit kernel (numba _kernels.fit_fibers) in Cython, one extension.
project('fitproto', 'c', 'cython',
  version: '0.0.1',
  meson_version: '>=1.2',
  default_options: ['buildtype=release', 'b_ndebug=if-release', 'c_std=c11'])

py = import('python').find_installation(pure: false)
omp = dependency('openmp')

# Bit-identical to numba: IEEE arithmetic in the written order, no fused multiply-add, no
# fast-math (meson's release build is -O3 without -ffast-math).
c_args = ['-ffp-contract=off', '-fno-fast-math', '-fno-math-errno']
cython_args = ['-X', 'boundscheck=False', '-X', 'wraparound=False', '-X', 'cdivision=True',
               '-X', 'initializedcheck=False', '-X', 'language_level=3']

py.extension_module('_fit', 'fitproto/_fit.pyx',
  c_args: c_args,
  cython_args: cython_args,
  dependencies: [omp],
  install: true,
  subdir: 'fitproto')

py.install_sources('fitproto/__init__.py', subdir: 'fitproto')
