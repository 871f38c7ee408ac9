"""Studies built on cosim: paper reproduction, sweeps, relay topology, ns-3 cross-checks."""
