"""The physics of one moment: the vehicle, the impact model, the contact rule, injury risk."""
