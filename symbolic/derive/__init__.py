"""Derivation engine: output derivatives, A(x), b(x), control laws, and the function specs to emit."""
