"""How a process runs on this machine: precision by CPU capability, thread count, malloc
policy. Imports nothing else of tdu, so every other package may use it."""
