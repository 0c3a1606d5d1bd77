"""Forward simulation: motion, brake, sensor, TTC, systems, run-out, the pipeline, the batch."""
