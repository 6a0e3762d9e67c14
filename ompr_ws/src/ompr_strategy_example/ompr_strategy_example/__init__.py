"""An example contour control strategy (README.md): `example_pd`."""
