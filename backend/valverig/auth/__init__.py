"""Accounts and access: roles, password hashing, credentials, login throttling.

Pure policy and primitives; the database side is :mod:`valverig.db.accounts` and
:mod:`valverig.db.audit`, the HTTP side :mod:`valverig.api.security`.
"""
