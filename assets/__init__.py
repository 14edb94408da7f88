"""The shipped weights and caches (package data ``modi.assets``; read through :mod:`modi.io.assets`)."""
