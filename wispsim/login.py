"""Panel sign-in against the users file (``WISPSIM_USERS_FILE``): Panel's own login page, cookies
and session handling, with the password checked against the file's scrypt hashes.

Registered as the ``panel.auth`` entry point ``wispsim-users`` (pyproject.toml), so it is served by
``panel serve --oauth-provider wispsim-users`` the way Panel serves its PAM provider.
"""

from __future__ import annotations

import logging
import os

from .users import UsersFileError, check_login, read_users

ENV_VAR = "WISPSIM_USERS_FILE"
log = logging.getLogger(__name__)


def _make_handler():
    from panel.auth import BasicLoginHandler

    class UsersFileLoginHandler(BasicLoginHandler):
        """Panel's basic login form; the file is re-read on every attempt, so `wispsim add-user` takes
        effect without a restart. The refusal ("Invalid username or password!") is Panel's, the same
        for an unknown name and a wrong password."""

        def _validate(self, username, password):
            path = os.environ.get(ENV_VAR, "")
            try:
                users = read_users(path)
            except UsersFileError as exc:
                log.error("sign-in refused: %s", exc)
                return False
            ok = check_login(users, username, password)
            if not ok:
                log.warning("sign-in refused for %r from %s", username[:64], self.request.remote_ip)
            return ok

    return UsersFileLoginHandler


def __getattr__(name):
    # Importing this module before Panel imports panel.auth, which loads its entry points and so asks
    # this half-imported module for the class: make it then (once), from the part of panel.auth
    # already defined.
    if name == "UsersFileLoginHandler":
        globals()[name] = cls = _make_handler()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


import panel.auth  # noqa: E402,F401  (may come back here through __getattr__, see above)

if "UsersFileLoginHandler" not in globals():
    UsersFileLoginHandler = _make_handler()
