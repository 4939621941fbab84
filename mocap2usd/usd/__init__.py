"""USD: authoring takes, reading the take a stage plays, layers over takes, validation."""
