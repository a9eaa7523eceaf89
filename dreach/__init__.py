"""dreach: spiking networks that learn, by dopamine-modulated STDP, to drive a robot arm to its targets."""

__version__ = "0.1.0"
