"""Spiking networks: NEST-exact reference models, the numba engine and the NEST backend."""
