"""``python -m flexsat``."""

from .cli import script

script()
