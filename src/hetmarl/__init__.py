"""hetmarl: heterogeneous multi-robot reinforcement learning (GPPO / HetGPPO on VMAS)."""

__version__ = "0.1.0"
