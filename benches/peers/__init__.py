"""Peers of vssea's simulator for ``benches/compare_peers.py``: the same plant and
controller written as a user of numpy, scipy or MuJoCo would write them."""
