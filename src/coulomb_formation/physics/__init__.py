"""Pure physics functions: Coulomb forces, sphere capacitance, gravity."""
