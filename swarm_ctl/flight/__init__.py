"""Flying a mission over MAVLink: the per-period tick, the sequence, and their wiring.

``tick`` is the pure control period that ``simulate`` flies too; ``sequence`` the phases;
``journal`` what they write down and ``outcome`` what it means (the exit codes);
``bringup`` readies one vehicle, ``actions`` commands many; ``check`` is the pre-flight
check over MAVLink; ``operator`` and ``relay`` carry viewers' commands and events in;
``fly`` (with ``check``'s entry point) and ``watch`` wire links, clock, log and viewers;
``embedded_stub`` and ``px4_sitl`` are the simulated vehicles, and ``port_probe`` makes
sure nothing else talks on their ports. May import every layer below: control, mavlink,
safety, record, view.
"""
