"""Validation against real flights: logged inputs replayed on our models, compared with what was measured.

``alfa`` / ``alfa_replay``: a Carbon Z T-28 under ArduPlane (CMU's ALFA dataset), pitch
error statistics as the paper prints them. ``nanobench`` / ``nanobench_replay``: a
Crazyflie 2.1 under Vicon (NanoBench), horizon errors of open-loop and closed-loop
replays. ``tuning`` tunes on the tuning data only; ``report`` and ``plots`` write the
report; ``tool`` is ``imflysim validate``. docs/validation.md has the figures.
"""
