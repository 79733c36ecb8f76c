"""How EcoAssist is used: the `ecoassist` command and its experiment configs."""
