"""Data link: the radio between UAVs and between UAVs and their ground stations.

The model (docs/datalink.md): path loss (free space, log-distance with seeded shadowing,
two-ray ground reflection), antenna patterns, terrain line of sight, thermal noise and
jamming, SNR → packet error curves per modulation (GFSK for SiK, LoRa, 802.11 OFDM),
airtime, transmit queues, a shared medium per channel (unslotted ALOHA with capture),
latency. :class:`~imflysim.datalink.network.DataLink` routes inter-UAV messages (it runs
in the lockstep coordinator); :class:`~imflysim.datalink.ground.GroundLink` carries each
node's MAVLink datagrams to and from its ground station and keeps the SiK radios'
``RADIO_STATUS`` figures. Statistics per link and node: ``statistics.py``. Parameters and
presets: ``schema/datalink.py``. This package must not import api, referee, runtime or
console (tests/test_imports.py).
"""
