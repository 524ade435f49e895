"""Sub-commands of ``piezoviz``: each has ``add_arguments(parser)`` and ``run(args)``."""
