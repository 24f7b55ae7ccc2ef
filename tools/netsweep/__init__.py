"""net-sweep: the network-impairment suite (docs/network.md)."""
