"""biaxdem service: a persistent run queue over the solver, JSON curves, and
the comparison page."""
