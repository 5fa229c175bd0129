"""The commands' libraries: what ``prtusd inspect``, ``check``, ``diff`` and ``bench`` call.

:mod:`.inspection` builds the JSON-able document of ``prtusd inspect`` and
:mod:`.inspect_table` prints it as a table; :mod:`.check` runs USD's
validators together with prtusd's own rules, which :mod:`.check_rules`
defines (``prtusd check``); :mod:`.metrics` compares two images (``prtusd
diff``: RMSE, PSNR, FLIP, idiff's rule); :mod:`.bench_plan` plans the sweep
of ``prtusd bench``, :mod:`.bench` bakes, renders and measures it, and
:mod:`.bench_report` turns its rows into error figures, the Markdown report
and the Pareto plot; :mod:`.terminal` is the command line's plumbing (the
progress bar on stderr, one-line errors, JSON output). Freshness is never
decided here but by :mod:`prtusd.store.provenance`. It may import every layer
below it — :mod:`prtusd.bake`, :mod:`prtusd.render`, :mod:`prtusd.reference`
and what they stand on — and of the layers only :mod:`prtusd.cli` imports it.
"""
