"""The data server: run folders of Parquet tables and tlogs, replay, and datasets (docs/recording.md).

- ``columns`` — snapshots ↔ tables, generically (every field a snapshot carries)
- ``segments`` — Parquet streams that survive a ``kill -9`` (segments, chunks, one file on close)
- ``run`` — the run folder: manifest, scenario, listing
- ``events`` — the event table (commands, console actions, crashes, run control)
- ``recorder`` — the writer thread the simulation hands snapshots to
- ``tlog`` — MAVLink telemetry logs (what QGroundControl and MAVProxy write)
- ``replay`` — a recorded run as snapshots, and a runner that plays it as if live
- ``export`` — datasets: Parquet, CSV, HDF5 with node and field selection; ``ulog`` — PX4 ULog per node

Nothing is imported here: the MAVLink streamer takes ``tlog`` alone, without pyarrow.
"""
