"""Independent truths for the tests: models of the same physics derived and computed another way.

Every module in this package imports nothing from ``wispsim`` (checked by
tests/test_truths_independence.py, which scans each module's imports).  A truth computes its own
inputs from their definitions (spin histories, deployment profiles, stage times, stiffness from the
tube's geometry) rather than taking them from the code under test, so that an error in the code's
inputs cannot be fed to both sides of a comparison and cancel.
"""
