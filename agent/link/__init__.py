"""The agent's MAVLink links (it owns them; the world, simplant, uses the same code):

- :mod:`.vehicle`: the connection to its own vehicle (``--connect``), connection strings;
- :mod:`.radio`: the peer-radio socket;
- :mod:`.signing`: MAVLink 2 signing (fleet key file, per-link signing state);
- :mod:`.datagram`: the datagram rules of MAVLink over UDP (fresh parser per datagram, bundling);
- :mod:`.tlog`: MAVProxy-style telemetry logs;
- :mod:`.dialect`: the MAVLink 2 dialect they all speak.
"""
