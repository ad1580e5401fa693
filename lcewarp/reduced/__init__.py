"""Reduced models: the analytic bimorph (SPEC Model 2) and the discrete array model (Model 3)."""
