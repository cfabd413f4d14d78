"""The command implementations behind ``fesdash`` (``cli.py`` only parses and dispatches): each module
registers one command. Like ``cli.py``, may import everything.
"""
