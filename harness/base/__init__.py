"""The bottom layer: errors, logging, atomic files and ownership markers, input limits, CSV,
HTML page rendering, the controller interface and the schema types. It imports no other layer.
"""

__all__: list[str] = []
