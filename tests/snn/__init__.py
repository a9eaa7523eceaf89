"""Tests of the spiking-network models."""
