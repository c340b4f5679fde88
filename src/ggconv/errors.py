"""User-facing errors: the CLI turns these into one ``error:`` line and exit status 2."""


class GGConvError(ValueError):
    """Bad input or an impossible option, explained in one line for the user."""


class MeshError(GGConvError):
    """A mesh file that is missing, unreadable, corrupt or unusable."""


class RankDeficientError(GGConvError):
    """A basis that should have Ne independent columns has fewer (it cannot be orthonormalized)."""
