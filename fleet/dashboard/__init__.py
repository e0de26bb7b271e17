"""``fleet dashboard``: the lab's live window onto the bus (and onto finished runs' logs).

:mod:`.bus_tap` subscribes and decimates, :mod:`.log_view` turns a run folder into the same
messages, :mod:`.server` serves the page in ``static/`` (uPlot vendored, no CDN) and the stop.
"""
