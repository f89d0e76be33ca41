"""The package version, in a module of its own: modules inside fopidlab import it from here, never from
the package root (``from fopidlab import __version__`` would import the root, whose lazy API reaches every
layer: an import circle)."""

__version__ = "0.1.0"
