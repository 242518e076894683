"""Readable numpy references for the compiled core (see :mod:`tests.reference.numpy_routes`)."""
