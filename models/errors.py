"""Exceptions raised while loading or using an arm model.

Every error names what was wrong (file, frame, joint) and, where there is a finite set of
valid choices, lists them.
"""

from __future__ import annotations


class ModelError(Exception):
    """Base class of every error raised by :mod:`models`."""


class UrdfError(ModelError):
    """A URDF file is missing or cannot be parsed."""


class FrameNotFound(ModelError):
    """The requested end frame is not in the model; the message lists the frames."""

    def __init__(self, frame: str, source: str, frames: list[str]):
        self.frame, self.source, self.frames = frame, source, frames
        super().__init__(
            f"end frame {frame!r} is not in {source}; frames are: {', '.join(frames)}"
        )


class JointNotFound(ModelError):
    """A joint named for locking is not in the model; the message lists the joints."""

    def __init__(self, joint: str, source: str, joints: list[str]):
        self.joint, self.source, self.joints = joint, source, joints
        super().__init__(f"joint {joint!r} is not in {source}; joints are: {', '.join(joints)}")


class UnknownArm(ModelError):
    """An arm name is neither in the catalog nor an existing URDF path."""

    def __init__(self, name: str, catalog: list[str]):
        self.name, self.catalog = name, catalog
        super().__init__(
            f"unknown arm {name!r}: not a catalog name ({', '.join(catalog)}) "
            "and not an existing .urdf file"
        )


class ConfigurationError(ModelError):
    """A joint configuration has the wrong shape or non-finite entries."""
