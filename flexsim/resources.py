"""Where flexsim's data lives: the arm specs (``models/``) and the committed controllers
(``controllers/``).

In a checkout (an editable install) they are the checkout's own folders, the editable source of
truth. In an installed wheel they are copies shipped inside the package (``flexsim/models``,
``flexsim/controllers``, declared as package data in ``pyproject.toml``), read through
``importlib.resources``. Nothing else in flexsim should build these paths by hand.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["PROJECT_ROOT", "MODELS_DIR", "CONTROLLERS_DIR"]

_CHECKOUT = Path(__file__).resolve().parent.parent


def _root() -> Path:
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "models").is_dir():
        return _CHECKOUT
    return Path(str(resources.files("flexsim")))


#: The folder that holds ``models/`` and ``controllers/`` (the checkout, or the installed package).
PROJECT_ROOT = _root()
MODELS_DIR = PROJECT_ROOT / "models"
CONTROLLERS_DIR = PROJECT_ROOT / "controllers"
