"""The base layer: units, errors, file formats, the parameter schema, package resources."""
