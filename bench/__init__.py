"""Benchmarks of dr_qp: ``dr-qp bench`` (see :mod:`dr_qp_bench.run`).

* :mod:`dr_qp_bench.scenes`: the deterministic tick every measurement gets;
* :mod:`dr_qp_bench.naive`: the straightforward NumPy implementation of pinv mode, for comparison;
* :mod:`dr_qp_bench.memory`: peak memory of a process that runs only the controller;
* :mod:`dr_qp_bench.run`: the command, its tables, its JSON and the targets.
"""
