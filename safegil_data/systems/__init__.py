from safegil_data.systems.base import System

__all__ = ["System"]
