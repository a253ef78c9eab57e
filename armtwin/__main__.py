from armtwin.cli import main

raise SystemExit(main())
