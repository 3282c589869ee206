"""Panel sign-in against the users file (``WISPSIM_USERS_FILE``): Panel's own login page, cookies
and session handling, with the password checked against the file's scrypt hashes.

Registered as the ``panel.auth`` entry point ``wispsim-users`` (pyproject.toml), so it is served by
``panel serve --oauth-provider wispsim-users`` the way Panel serves its PAM provider. Only
``panel.auth`` is imported here: Panel loads this module while it imports ``panel.auth`` itself.
"""

from __future__ import annotations

import logging
import os

from panel.auth import BasicLoginHandler

from .users import UsersFileError, check_login, read_users

ENV_VAR = "WISPSIM_USERS_FILE"
log = logging.getLogger(__name__)


class UsersFileLoginHandler(BasicLoginHandler):
    """Panel's basic login form; the file is re-read on every attempt, so `wispsim add-user` takes
    effect without a restart. The refusal ("Invalid username or password!") is Panel's, the same for
    an unknown name and a wrong password."""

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
