"""What the trained-model routes refuse, each with a detail that says what to do."""

from ..errors import NotFound


class ModelNotFound(NotFound):
    """No trained model with this id for the surgery."""

    slug = "model-not-found"
    title = "Model not found"
