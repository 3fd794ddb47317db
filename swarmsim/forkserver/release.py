"""Imported last by a forkserver of :mod:`swarmsim.processes`: Python's default SIGINT
handler back, for the workers it forks (see :mod:`swarmsim.forkserver`)."""

import signal

signal.signal(signal.SIGINT, signal.default_int_handler)
