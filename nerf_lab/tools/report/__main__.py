from nerf_lab.tools.report import main

raise SystemExit(main())
