"""velkin: velocity-level kinematics and control of an RRP arm over Eclipse Zenoh."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("velkin")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
