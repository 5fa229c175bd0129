"""Placeholder: replaced by the schema module (registration, prt: attributes)."""


def register() -> None:
    pass
