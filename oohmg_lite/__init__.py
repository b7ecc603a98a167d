"""oohmg-lite: a runnable, teachable kit for OOHMG (Lin et al., CVPR 2023), "Being Comes from
Not-being: Open-vocabulary Text-to-Motion Generation with Wordless Training".

Data flows one way: text -> teacher feature -> generator -> prior decoder -> rotations -> skeleton ->
body -> renderer / viewer. Import the module you need (``from oohmg_lite import skeleton``).
"""
from .errors import OohmgError

__version__ = "0.1.0"
__all__ = ["OohmgError", "__version__"]
