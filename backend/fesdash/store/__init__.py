"""Persistence (DESIGN.md section 4): models, engine, migrations, repositories, the sample codec and the
recorder sink. The only package that speaks SQL."""
