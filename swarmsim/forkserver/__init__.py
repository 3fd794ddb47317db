"""Modules a forkserver started by :mod:`swarmsim.processes` imports around its preload.

A terminal's Ctrl-C goes to its whole foreground process group, the forkserver included.
While the forkserver imports its preload (a second or two), Python's default handler would
turn it into a KeyboardInterrupt there and print the import's traceback under the command's
own "interrupted" message; the command answers the Ctrl-C itself and stops the forkserver.
So :mod:`swarmsim.forkserver.hold`, imported first, has the forkserver ignore SIGINT, and
:mod:`swarmsim.forkserver.release`, imported last, gives it Python's default handler back.
multiprocessing's forkserver then ignores SIGINT itself while it serves, and gives its
workers the handler it found after the preload: the default one, so that workers behave as
without these modules.
"""
