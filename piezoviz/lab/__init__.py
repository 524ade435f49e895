"""The lab at a glance: every bench on the network in one table, and a Stop for each.

:mod:`~piezoviz.lab.table` keeps what each bench is doing (free of the wire and
of the web); :mod:`~piezoviz.lab.listen` hears every bench into it and sends a
bench's Stop; :mod:`~piezoviz.lab.web` serves it as a page (``piezoviz lab``).
"""
