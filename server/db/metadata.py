"""Every table of the service, for Alembic and for tests: importing this registers all models."""

from ..auth import models as _auth  # noqa: F401
from ..calibrations import models as _calibrations  # noqa: F401
from ..corrections import models as _corrections  # noqa: F401
from ..jobs import models as _jobs  # noqa: F401
from ..labelstudio import models as _labelstudio  # noqa: F401
from ..segmentations import models as _segmentations  # noqa: F401
from ..surgeries import models as _surgeries  # noqa: F401
from ..trained_models import models as _trained_models  # noqa: F401
from .base import Base

metadata = Base.metadata

__all__ = ["metadata"]
