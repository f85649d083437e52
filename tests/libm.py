"""The C library's elementary functions, element by element over numpy arrays: what the
compiled kernels (numba) call on every machine, for the numpy forms the tests compare them
with to the bit.

numpy's own ``arctan``, ``power`` and ``exp`` are the C library's where numpy has no SIMD
loop for them, but on CPUs with AVX-512 numpy runs loops of its own, a unit in the last
place away now and then (numpy 2.4 on an AMD EPYC, of 400,000 arguments: ``arctan`` 877
in [0, 2], ``x ** 4.0`` 21,187, ``exp`` 18,424), which no kernel can match. (The drivers'
EIDM keeps numpy's ``tanh`` on purpose, platoonlc.traffic.eidm, and so does its form.)
"""

import math

import numpy as np

atan = np.vectorize(math.atan, otypes=[float])
pow = np.vectorize(math.pow, otypes=[float])  # noqa: A001 (the C library's name)
exp = np.vectorize(math.exp, otypes=[float])
