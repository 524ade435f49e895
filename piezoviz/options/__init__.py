"""Option groups shared by the commands, each defined once.

- :mod:`piezoviz.options.curve`: the path (``--curve``/``--implicit``/``--parametric``, α, Δs, ...)
- :mod:`piezoviz.options.transport`: ``--transport``, zenoh and CAN options
- :mod:`piezoviz.options.sinks`: rerun sinks (``--save``, ``--spawn``, ``--connect``,
  ``--serve-web``)

Each module has ``add_*_arguments(parser)`` and a ``*_from_args(args)`` that
builds the library object, in the manner of zenoh-python's examples.
"""
