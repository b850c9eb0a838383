from darcjax.train import main

raise SystemExit(main())
