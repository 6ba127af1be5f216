"""The bench's own systems: the handwriting robot (Sections 2, 4, 5) and the finger (Section 3)."""

__all__: list[str] = []
