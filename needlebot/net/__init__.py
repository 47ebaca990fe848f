"""The robot and the controller as separate real-time processes over UDP: the wire format, the
clock estimate, the sender-side impairment, the two processes (``docs/net.md``). Imports
nothing itself: the processes' modules load MuJoCo and the controllers."""
