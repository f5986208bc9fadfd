"""``python -m flexsat``."""

from .cli.main import script

script()
