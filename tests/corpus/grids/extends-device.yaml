name: dev
extends: /dev/zero
