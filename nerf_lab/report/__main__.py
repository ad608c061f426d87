from nerf_lab.report import main

raise SystemExit(main())
