"""The case library, shipped inside the package as ``crashviz.library`` (see README.md here).

This folder is data, not code: the wheel maps it to ``crashviz/library`` so that an installed
crashviz finds its cases through :mod:`importlib.resources`, from any working directory.
"""
