"""slipcli: localization of wheeled mobile robots from slip ratio estimation."""

__version__ = "0.1.0"
