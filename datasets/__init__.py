"""The synthetic glass dataset: procedural glassware, scenes, renders and grasp labels."""

__all__: list[str] = []
