"""``python -m flexsat``."""

from .cli import console

console()
