"""Repositories: the only code that builds queries. Each function takes an open ``Session``; the caller
owns the transaction (commit or roll back)."""
