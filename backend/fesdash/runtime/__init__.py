"""The control process: its deadline loop, the safety gate (the only way to a stimulator), the procedures
(max-voltage test, identification run, tracking run) as per-tick state machines, and the publishing of
samples and events to sinks it is handed; plus the client proxy the web process uses to talk to it.

May import ``fesdash.science`` and ``fesdash.devices``. Knows nothing of the store or the web. The only
package that starts processes or threads.
"""
