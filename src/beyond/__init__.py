"""beyond: Object-Goal Navigation (the BEyond method) with an embedded Habitat-style simulator."""

__version__ = "0.1.0"
