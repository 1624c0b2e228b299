"""Strapdown navigation: the mechanization (:mod:`.mechanization`, with its numba kernels in
:mod:`._kernels`) and free-inertial navigation of a motion stream against its truth
(:mod:`.free_inertial`). Imports only :mod:`ins_sim.core`."""
