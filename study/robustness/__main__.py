"""``python -m study.robustness``: the robustness section alone (:func:`study.robustness.main`)."""

from study.robustness import main

raise SystemExit(main())
