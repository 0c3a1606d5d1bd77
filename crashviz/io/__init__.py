"""Exchange formats of other tools: OpenSCENARIO and OpenDRIVE."""
