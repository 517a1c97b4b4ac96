"""``grasp`` for a torchrun whose rank 0 dies at its second validation, as a session ending would.

Run by ``test_distributed.py`` through ``torchrun``; not a test module itself.
"""

import sys

import models.training.loop as training
from service.cli import main

real = training._validate
calls: list[int] = []


def dies_on_second_validation(*args):
    calls.append(1)
    if len(calls) == 2:
        raise KeyboardInterrupt("session ended")
    return real(*args)


training._validate = dies_on_second_validation
sys.exit(main())
