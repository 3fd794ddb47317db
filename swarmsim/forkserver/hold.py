"""Imported first by a forkserver of :mod:`swarmsim.processes`: SIGINT ignored during its
preload (see :mod:`swarmsim.forkserver`)."""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
