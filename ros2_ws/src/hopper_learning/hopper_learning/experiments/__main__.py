"""python -m hopper_learning.experiments NAME ..."""
from . import main

raise SystemExit(main())
