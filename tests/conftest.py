import os

import matplotlib

matplotlib.use("Agg")
os.environ.setdefault("AFOTIS_QUICK", "1")
