from flexsim.cli import main
import sys

sys.exit(main())
