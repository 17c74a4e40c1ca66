"""The CyberOctopus simulator: batched Cosserat rods (numba), muscles, suckers, contact."""
