"""The composition root: the only package that imports controller, sim and server together
(the ``jumbo`` command, ``jumbo up``, ``jumbo round``, the in-process round, process spawning)."""
