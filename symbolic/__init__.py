"""Build-time half of the toolchain: models, derivations and code emission. The only sympy importer."""
