"""One exception type per domain. Every message names the file (and line where it applies)."""


class ModiError(Exception):
    """Base class of every error the project raises on purpose."""


class BVHError(ModiError):
    """A BVH file could not be read or written (message names file and line)."""


class SkeletonError(ModiError):
    """A skeleton does not fit what was asked (missing joints, mismatched hierarchy)."""


class DataError(ModiError):
    """A dataset file or source is missing, malformed or inconsistent."""


class CheckpointError(ModiError):
    """A checkpoint is missing, truncated, or belongs to another skeleton/config."""



class Cancelled(Exception):
    """A long job stopped because its caller asked it to (not an error: nothing is reported)."""
