import os
import sys
from pathlib import Path

# Headless everywhere: pygame draws off-screen, matplotlib needs no display.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))
