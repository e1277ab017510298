"""Dynamical models of Coulomb formations."""
