"""Test-suite settings.

The default suite runs the derivatives on CasADi's virtual machine (QUADHZD_COMPILE=0) so that
a clean CI machine does not spend minutes compiling the point functions of every problem form
the tests build; tests/test_compiled.py turns compilation on, with its own cache directory, to
test the compiled path and its fallbacks.
"""

import os

os.environ.setdefault("QUADHZD_COMPILE", "0")
