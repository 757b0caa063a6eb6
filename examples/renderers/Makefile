# The example renderer and its deliberately wrong variants, all from minirast.c.
#
#   make           build/minirast, build/minirast-affine, -nogamma, -noclip, -ties,
#                  -corners, -yflip, -blinn
#   make clean     remove build/
#
# Needs a C11 compiler, cJSON (Debian: libcjson-dev) and libpng (libpng-dev).

CC ?= cc
CFLAGS ?= -O2
CFLAGS += -std=c11 -Wall -Wextra -D_DEFAULT_SOURCE
LDLIBS := -lcjson -lpng -lm

BUILD := build
# variant name → the compile-time switch that makes it wrong
VARIANTS := affine:NO_PERSPECTIVE nogamma:NO_GAMMA noclip:NO_CLIP ties:ALL_TIES_IN \
            corners:PIXEL_CORNERS yflip:ROWS_BOTTOM_UP blinn:BLINN_FOR_PHONG
PROGRAMS := $(BUILD)/minirast $(foreach v,$(VARIANTS),$(BUILD)/minirast-$(word 1,$(subst :, ,$(v))))

.PHONY: all clean
all: $(PROGRAMS)

$(BUILD):
	mkdir -p $@

$(BUILD)/minirast: minirast.c Makefile | $(BUILD)
	$(CC) $(CFLAGS) -o $@ $< $(LDLIBS)

define variant
$(BUILD)/minirast-$(1): minirast.c Makefile | $(BUILD)
	$$(CC) $$(CFLAGS) -D$(2) -o $$@ $$< $$(LDLIBS)
endef
$(foreach v,$(VARIANTS),$(eval $(call variant,$(word 1,$(subst :, ,$(v))),$(word 2,$(subst :, ,$(v))))))

clean:
	rm -rf $(BUILD)
