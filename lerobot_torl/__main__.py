import sys

from lerobot_torl.doctor import main

if __name__ == "__main__":
    if sys.argv[1:2] == ["doctor"]:
        sys.exit(main(sys.argv[2:]))
    print("usage: python -m lerobot_torl doctor")
    sys.exit(2)
