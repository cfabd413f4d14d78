"""Persistence: SQLAlchemy 2.0 models, the engine and sessions, repositories, the sample-chunk codec and
the recorder sink that writes sample chunks. The only package that speaks SQL.

May import sqlalchemy.
"""
