"""Built-in scenes (YAML): the five experiments of thesis Table 5.1 / Fig. 5.7."""
