"""DUO: diffusion-based uncertainty-aware optimization (pure algorithm, no I/O)."""
