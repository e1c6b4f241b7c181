"""Formal verification of a policy network against a state-dependent bound spec (``sdab verify``)."""
