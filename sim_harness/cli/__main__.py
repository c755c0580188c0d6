from sim_harness.cli.main import main

raise SystemExit(main())
