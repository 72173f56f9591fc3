schema: !!python/object/apply:os.system ["echo pwned > /tmp/pincal-pwned"]
