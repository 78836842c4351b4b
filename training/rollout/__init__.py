"""Episodes of any action function on the PettingZoo env: seeded, in lockstep, traced, recorded."""
