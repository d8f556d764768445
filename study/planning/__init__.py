"""The solve: relaxation schedules (the homotopy), the collocation start and mesh refinement, and
``solve()``, which runs them and hands the returned point to the verdict."""
