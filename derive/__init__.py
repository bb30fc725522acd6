"""Derive, check and generate the kinematics of Tricept-family parallel robots.

Pipeline: geometry (TOML) -> model (SymPy) -> kernels (straight-line programs) -> emit
(CSE, printers, Jinja templates) -> generated/.  The paper's printed equations live in
``paper`` and are set against the model by ``check``.
"""

__version__ = "0.1.0"
