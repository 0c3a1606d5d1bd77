"""The case: its schema and loading, the case tools and the library generator."""
