"""The service layer: the domain rules between the routes and the database. A route validates
its input and calls one function here (or a repository in :mod:`valverig.db` for a plain
read); these functions read and write through the repositories and decide with the physics.

    job_checks      reach, runnable, sizing, stability and calibration of a job on a rig
    run_queue       queueing a run: its refusals and its snapshot
    campaign_setup  validating a campaign and planning its definition
    trace_view      a run's trace for plotting (min/max decimation)
"""
