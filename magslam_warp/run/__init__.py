"""The one-recording application (the ``run`` command's library side).

:func:`~.runner.run_recording` runs the filter on one recording in every requested mode and
writes maps, trajectories, figures and an optional Foxglove file; :mod:`.particles` drives the
engine entry by entry to keep every step's particle cloud (for Foxglove); :mod:`.figures` draws
the run's figures.
"""
