"""`python -m ecoassist.pipelines …`: the same command line as the `ecoassist` script."""

from ecoassist.pipelines.cli import main

raise SystemExit(main())
