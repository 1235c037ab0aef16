"""The control worker: run store (claim, leases, results), trace writer, reaper, runner.

Submodules are imported where they are used; this package imports nothing on its own.
"""
