"""Run-time assets (the car mesh), shipped inside the package as ``crashviz.assets``.

``make_car.py`` here rebuilds ``car.glb``; the app only reads the committed file.
"""
