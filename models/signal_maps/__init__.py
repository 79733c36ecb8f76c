"""Signal maps of foreign FMUs (examples and our variant FMUs)."""

from pathlib import Path

SIGNAL_MAPS = Path(__file__).resolve().parent
OEM_DEMO_MAP = SIGNAL_MAPS / "oem_demo.yaml"
BOX_DEMO_MAP = SIGNAL_MAPS / "box_demo.yaml"
