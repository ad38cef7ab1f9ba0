"""Test-wide settings: the spectra database lives in a temporary folder, never in the user's data directory."""

import os
import tempfile

_DB_DIR = tempfile.mkdtemp(prefix="fluorosim-test-db-")
# set before anything opens the database; subprocesses started by tests inherit it
os.environ.setdefault("FLUOROSIM_DATABASE_URL", f"sqlite:///{os.path.join(_DB_DIR, 'spectra.db')}")
