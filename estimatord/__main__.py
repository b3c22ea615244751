"""python -m estimatord"""
import sys

from estimatord.cli import main

sys.exit(main())
