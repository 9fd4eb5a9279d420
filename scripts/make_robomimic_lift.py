"""Make a robomimic-format Lift (Panda) demo file with robosuite and a scripted expert.

    .venv/bin/python scripts/make_robomimic_lift.py --output lift.hdf5 [--demos 12] [--valid 2]
        [--seed 0] [--image-size 84] [--camera agentview] [--no-images] [--max-steps 120]
        [--schema robosuite|robomimic]

The maker is :mod:`gcl.pipelines.lift_file` (its docstring says what the file holds); this script is
its command line, with a progress bar on stderr and one line at the end.
"""

from __future__ import annotations

import sys

from gcl.pipelines.lift_file import main

if __name__ == "__main__":
    sys.exit(main())
