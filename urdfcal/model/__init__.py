"""The kinematic model: the CPC parametrisation and the frames around the chain (m, rad)."""
