"""Exploratory screen: a centred initial design for DUO on the octopus."""
