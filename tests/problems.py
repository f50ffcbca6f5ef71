"""The shared problem factories, for tests that import them as ``problems``.

They live in :mod:`tpqp.problems`; this module re-exports them.
"""

from tpqp.problems import *  # noqa: F403
from tpqp.problems import __all__  # noqa: F401
