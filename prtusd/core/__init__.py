"""The bottom layer: what every layer needs and nothing domain-specific.

:mod:`.errors` holds :class:`~prtusd.core.errors.PrtError`, the one
exception the command line turns into a line on stderr and an exit code;
:mod:`.progress` the :class:`~prtusd.core.progress.Reporter` callback through
which the library reports phases, progress and warnings (it never prints);
:mod:`.output` atomic single- and multi-file output (temporary names renamed
together, nothing left behind on failure); :mod:`.version` the package
version that ``prt:bake:version``, the EXR headers and ``--version`` carry.
It imports no other layer of prtusd (only the standard library), so every
layer may import it.
"""
