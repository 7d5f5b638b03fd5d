"""The ground-control side: everything that talks to the operator or to a vehicle.

:mod:`.cli` (the ``gcs`` commands, one module per group; one error boundary), :mod:`.app` (the
operator app: one local window), :mod:`.workflow` (the steps both of them run: explore, proxy,
plan, upload, fly), :mod:`.link` (MAVSDK connection and readiness), :mod:`.mission_items`
(plan → MAVLink mission items and sorties), :mod:`.geofence`, :mod:`.upload` (upload with
read-back comparison), :mod:`.session` and :mod:`.monitor` (flying and watching a plan),
:mod:`.photos` (download over MAVLink FTP), :mod:`.flightlog`, :mod:`.sitl` (PX4 SITL),
:mod:`.sim` (our simulated vehicle) and :mod:`.simulator` (it as a subprocess, ``gcs demo``),
:mod:`.preview` (meshcat), :mod:`.report`, :mod:`.export` and :mod:`.import_plan` (other
tools' formats). Planning itself is :mod:`planning`; the true synthetic world is
:mod:`simworld`.
"""
