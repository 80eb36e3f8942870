"""The main job (``gyrocompass_demo``): the paper's 15-min headline case over real DDS, in one process.

For each alignment method (default ``double``, ``kalman_two_position`` and ``kalman``,
the consistent single-position filter) a fresh run of the same nodes in one executor:

1. :func:`make_context` - an rclpy Context with localhost-only discovery (once);
2. :func:`start_simulator` - the ``platform_simulator`` node at a large real-time
   factor, holding at t = 0 until the other nodes have subscribed;
3. :func:`start_alignment` - the ``alignment`` node on sim time (``use_sim_time``),
   which commands the 180 deg turn through ``platform/index`` when its method wants it;
4. one observer of every simulator and alignment topic: :func:`start_recorder`, the
   ``recorder`` node writing the run to a bag (``out/main_job_<time>/<method>``; the
   report is read from the bag, :class:`RecordedRun`), or with ``--no-record`` the
   :class:`RunMonitor` node, which keeps what arrives;
5. :func:`run` - spins until the simulator finished and everything published arrived;
   a :class:`PaceGovernor` holds the simulator back while the alignment lags (a busy
   machine), so the turn is commanded on time;
6. :func:`summarize` / :func:`print_summary` - per method the final heading, its error
   against ``sim/truth/heading``, its sigma, the sim time after which the error stays
   within 0.1 deg, the achieved real-time factor (from t = 0) and the messages lost;
   :func:`run_table` / :func:`print_table` - for the first run, a row every ``every_s``
   of sim time: the readings, single gyrocompassing (chi = atan2(Vy, Vx), tens of
   degrees off with the paper's 3 deg/h drifts, DESIGN.md §1) and the alignment.

The simulator runs ``duration_s + margin_s`` (930 s): double gyrocompassing counts its
340 s in position 2 from the end of the turn, and the turn starts when the
``platform/index`` call arrives, a few steps after the schedule asked for it.

The package: :mod:`~gyrocompass_ros.main_job.cli` (the command line, ``main``),
:mod:`~gyrocompass_ros.main_job.runner` (context, nodes, the pace governor, one run per
method), :mod:`~gyrocompass_ros.main_job.monitor` (what arrived over DDS) and
:mod:`~gyrocompass_ros.main_job.report` (errors against the truth, tables, summary).
"""
