"""Analysis tools: static equilibria and their charges, linearisation and modes."""
