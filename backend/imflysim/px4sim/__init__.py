"""PX4 in the loop: PX4's simulator interface (``simulator_mavlink``) on the simulator's side.

Per node flown by PX4: a TCP listener PX4 connects to (``link.py``), the HIL messages
built from our sensor models (``messages.py``), lockstep with PX4 (``lockstep.py``), the
airframe output maps as data (``airframes.py``, ``airframes.yaml``), the PX4 launcher
(``launcher.py``) and a protocol peer that behaves as PX4's client (``peer.py``).
See docs/px4.md.
"""
