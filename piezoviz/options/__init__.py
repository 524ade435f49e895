"""Option groups shared by the commands, each defined once.

- :mod:`piezoviz.options.curve`: the path (``--curve``/``--implicit``/``--parametric``, α, Δs, ...)
- :mod:`piezoviz.options.transport`: ``--transport``, ``--bench``, zenoh and CAN options
- :mod:`piezoviz.options.sinks`: rerun sinks (``--save``, ``--spawn``, ``--rerun-connect``,
  ``--serve-web``)
- :mod:`piezoviz.options.flow`: a run's flow control (``--window``, ``--batch``, ...)
- :mod:`piezoviz.options.board`: the virtual board (``--speed``, ``--slip``, ``--noise``, ...)

Each module has ``add_*_arguments(parser)`` and a ``*_from_args(args)`` that
converts its options into typed settings (a library object, or a frozen
dataclass of them), in the manner of zenoh-python's examples.  A command
converts its arguments once, at its top, and hands the settings down.
"""
