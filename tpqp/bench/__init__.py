"""Benchmark building blocks: environment metadata, timing method, scaling sweeps.

Three modules, each importable on its own; ``import tpqp`` does not import
this package (it needs ``threadpoolctl`` and does work at run time that a
control loop never needs):

- :mod:`tpqp.bench.environment`: :func:`~tpqp.bench.environment.pin_blas_threads`
  and :func:`~tpqp.bench.environment.environment` (the metadata recorded next
  to every result);
- :mod:`tpqp.bench.timing`: how one call is timed, how cases are interleaved,
  summarized and compared by ratio to a baseline of the same run;
- :mod:`tpqp.bench.scaling`: cost per solve as the number of variables and
  the number of levels grow, in long format
  (:data:`~tpqp.bench.scaling.SCALING_COLUMNS`).

The package re-exports nothing, so that a function never shadows its module:
``tpqp.bench.environment`` is the module, and
``from tpqp.bench.environment import environment`` the function. It knows
nothing of robots or scenarios: it times callables and solves
:class:`tpqp.Level` stacks.
"""
