"""Pure numerics: the muscle model and its simulation (the plant), identification, controllers
(hybrid ADRC, linear ADRC, PID), references, error statistics, tuning and offline closed-loop simulation.

May import numpy and scipy, nothing else of ours. Never does I/O, never sleeps, never knows about threads
or processes: every function here can be called from a test, a notebook, the CLI or the control loop.
"""
