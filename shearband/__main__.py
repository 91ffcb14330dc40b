from shearband.cli import main

raise SystemExit(main())
