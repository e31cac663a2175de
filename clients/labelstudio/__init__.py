"""Push a surgery's masks into a Label Studio project as tasks with predictions, through Label
Studio's REST API (docs/client.md, "Label Studio").

Our `labelstudio` export is such a list of tasks already (docs/api.md): one image task per
frame, `data.image` the frame's URL on the SSTS server, `data.surgery` and `data.frame` saying
which frame it is, and one prediction of `brushlabels` regions. `push` checks that the
project's labelling config can show them, imports the frames the project does not hold and
updates those it does (matched by surgery and frame).

`pull` goes the other way: the project's annotations, Label Studio's JSON export of its
annotated tasks, sent to the SSTS server as the surgery's corrections.
"""

from ._api import LabelStudio
from ._auth import LabelStudioAuth, TokenKind, token_kind
from ._config import DATA_KEY, FROM_NAME, LABEL_CONFIG, TO_NAME, check_label_config, label_config, used_labels
from ._errors import LabelStudioError
from ._pull import PullResult, pull
from ._push import BATCH_TASKS, SSTS_MODEL_VERSION, PushResult, public_base, push, with_public_url

__all__ = [
    "BATCH_TASKS",
    "DATA_KEY",
    "FROM_NAME",
    "LABEL_CONFIG",
    "SSTS_MODEL_VERSION",
    "TO_NAME",
    "LabelStudio",
    "LabelStudioAuth",
    "LabelStudioError",
    "PullResult",
    "PushResult",
    "TokenKind",
    "check_label_config",
    "label_config",
    "public_base",
    "pull",
    "push",
    "token_kind",
    "used_labels",
    "with_public_url",
]
